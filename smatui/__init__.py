"""smatui: bench software for shape memory alloy muscle fatigue trials."""

from .core.hot_path import use_source_if_stale

__version__ = "0.1.0"

#: None when the compiled hot path is in use; otherwise why the Python source runs (see smatui/core/hot_path.py).
HOT_PATH_NOT_COMPILED = use_source_if_stale()
