"""Build of the one compiled part: the simulated rig's numeric core (smatui/rig/_simcore.c), the wire plant's
Euler substeps and the thermocouple readings.

Optional: without a C compiler the install goes on and the simulated rig runs its reference Python versions
(the same numbers, slower). Everything else about the package is in pyproject.toml.
"""

import sys

from setuptools import Extension, setup

# No fused multiply-add: Python rounds every product and sum on its own, and the compiled code must give the
# same bits (aarch64 compilers fuse by default).
FP_FLAGS = [] if sys.platform == "win32" else ["-ffp-contract=off"]

setup(
    ext_modules=[
        Extension("smatui.rig._simcore", ["smatui/rig/_simcore.c"], extra_compile_args=FP_FLAGS, optional=True)
    ]
)
