"""Build of the one compiled part: the simulated wire plant's Euler substeps (smatui/rig/_plant_step.c).

Optional: without a C compiler the install goes on and the plant runs its reference Python version (same
numbers, slower). Everything else about the package is in pyproject.toml.
"""

import sys

from setuptools import Extension, setup

# No fused multiply-add: Python rounds every product and sum on its own, and the compiled substeps must give
# the same bits (aarch64 compilers fuse by default).
FP_FLAGS = [] if sys.platform == "win32" else ["-ffp-contract=off"]

setup(
    ext_modules=[
        Extension("smatui.rig._plant_step", ["smatui/rig/_plant_step.c"], extra_compile_args=FP_FLAGS, optional=True)
    ]
)
