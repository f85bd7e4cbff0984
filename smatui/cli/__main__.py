"""``python -m smatui.cli``: the same as the ``smatui`` command."""

from . import console_main

console_main()
