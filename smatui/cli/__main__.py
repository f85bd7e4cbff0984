"""``python -m smatui.cli``: the same as the ``smatui`` command."""

import sys

from . import main

sys.exit(main())
