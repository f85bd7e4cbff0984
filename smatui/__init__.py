"""smatui: bench software for shape memory alloy muscle fatigue trials."""

__version__ = "0.1.0"
