"""The compiled part. Everything else about the package is in pyproject.toml.

The hot path (smatui/core/hot_path.py lists it: the control loop, supervisor, generators, plausibility checks,
records, the clock, the simulated rig and its plant) compiled by mypyc from its own Python source.

It is optional: without a C compiler or mypy the install goes on and the Python source runs, with the same
results, slower. The build records each hot module's source digest so that a later edit of the source is
never shadowed by an older build (smatui/core/hot_path.py explains).
"""

import json
import runpy
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

HERE = Path(__file__).resolve().parent
HOT = runpy.run_path(str(HERE / "smatui" / "core" / "hot_path.py"))  # standard library only: safe before install

# No fused multiply-add: Python rounds every product and sum on its own, and the compiled code must give the
# same bits (aarch64 compilers fuse by default).
FP_FLAGS = [] if sys.platform == "win32" else ["-ffp-contract=off"]


def _say(message: str) -> None:
    print(f"smatui setup: {message}", file=sys.stderr)


def hot_path_extensions() -> list[Extension]:
    """mypyc's extensions for the hot modules, or none (with the reason) where mypyc cannot build them."""
    try:
        from mypyc.build import mypycify
    except ImportError as exc:
        _say(f"mypyc is not available ({exc}): the hot path stays Python")
        return []
    paths = [str(HOT["source_path"](m, HERE / "smatui").relative_to(HERE)) for m in HOT["HOT_MODULES"]]
    try:
        extensions = mypycify(paths, group_name=HOT["GROUP_NAME"], opt_level="3")
    except (Exception, SystemExit) as exc:  # mypy's type errors end in SystemExit
        _say(f"mypyc could not translate the hot path ({exc!r}): it stays Python")
        return []
    for ext in extensions:
        ext.optional = True
        ext.extra_compile_args = [*ext.extra_compile_args, *FP_FLAGS]
    return extensions


class BuildExt(build_ext):
    """Builds the extensions, then keeps the hot path whole or not at all, and records its sources' digests."""

    def run(self) -> None:
        super().run()
        hot_names = {HOT["GROUP_NAME"] + "__mypyc", *HOT["HOT_MODULES"]}
        outputs = [Path(self.get_ext_fullpath(e.name)) for e in self.extensions if e.name in hot_names]
        record = Path(self.get_ext_fullpath("smatui.record")).parent / HOT["BUILD_RECORD"]
        if outputs and all(p.exists() for p in outputs):
            record.write_text(json.dumps(HOT["source_digests"](HERE / "smatui"), indent=1, sort_keys=True) + "\n")
            return
        for path in [*outputs, record]:
            path.unlink(missing_ok=True)  # a part of the group would fail to import: none of it
        if outputs:
            _say("the compiled hot path did not build (see the compiler's messages above): it stays Python")


setup(
    ext_modules=hot_path_extensions(),
    cmdclass={"build_ext": BuildExt},
)
