"""Lets the analysis tests import their shared planted-data module (``planted.py``) under importlib mode."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
