"""The core never imports Textual: only smatui.tui (and the CLI that starts it) may."""

import subprocess
import sys

import pytest

CORE = [
    "smatui.control.loop",
    "smatui.control.calibration",
    "smatui.rig.sim",
    "smatui.rig.factory",
    "smatui.rig.serial_rig",
    "smatui.rig.emulated",
    "smatui.store.session",
    "smatui.store.bundles",
    "smatui.analysis.report",
    "smatui.analysis.commands",
    "smatui.analysis.lift",
    "smatui.procedures.fatigue",
    "smatui.procedures.lift",
    "smatui.procedures.checks",
    "smatui.vision.runner",
    "smatui.vision.video_track",
    "smatui.vision.board_calib",
    "smatui.procedures.bench",
    "smatui.procedures.demo",
]


@pytest.mark.parametrize("module", CORE)
def test_core_module_does_not_import_textual(module):
    code = f"import sys, {module}; bad = [m for m in sys.modules if m.split('.')[0] in ('textual', 'rich')]; print(bad)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_headless_cli_commands_do_not_load_textual():
    code = (
        "import sys; from smatui import cli; cli.build_parser(); "
        "print([m for m in sys.modules if m.startswith('textual')])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "[]", out.stderr


def test_only_the_store_opens_hdf5_files():
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "smatui"
    offenders = []
    for path in root.rglob("*.py"):
        if path.relative_to(root).parts[0] == "store":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            if any(n.split(".")[0] == "h5py" for n in names):
                offenders.append(f"{path.relative_to(root)}:{node.lineno}")
    assert not offenders, "HDF5 belongs to smatui/store/: " + ", ".join(offenders)


# --- the layers point one way ---------------------------------------------------------------------------
# front ends (cli, tui) -> procedures -> control, analysis, vision -> rig, store -> core (and smatui's version).
# A package may import its own modules and any lower layer; peers of one layer stay apart, except that the
# CLI starts the TUI.
LAYER = {
    "smatui": 0,
    "core": 0,
    "rig": 1,
    "store": 1,
    "control": 2,
    "analysis": 2,
    "vision": 2,
    "procedures": 3,
    "cli": 4,
    "tui": 4,
}
# The package's __init__ runs core/hot_path.py's guard before any other module of smatui is imported.
ALLOWED_PEERS = {("cli", "tui"), ("smatui", "core")}
QUIET = ("analysis", "vision", "procedures", "control", "rig", "store", "core")  # never print, no argparse


def _modules():
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "smatui"
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        package = ["smatui", *parts[:-1]]  # the package a relative import starts from
        yield path.relative_to(root), package, ast.parse(path.read_text())


def _imported(node, package) -> list[str]:
    import ast

    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom):
        if node.level:
            base = package[: len(package) - node.level + 1]
            return [".".join(base + ([node.module] if node.module else []))]
        return [node.module or ""]
    return []


def _layer_of(dotted: str) -> str:
    parts = dotted.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in LAYER else "smatui"


def upward_imports(modules=None) -> list[str]:
    import ast

    bad = []
    for rel, package, tree in modules if modules is not None else _modules():
        src = rel.parts[0] if len(rel.parts) > 1 else "smatui"
        for node in ast.walk(tree):  # imports inside functions count too
            for target in _imported(node, package):
                if target.split(".")[0] != "smatui":
                    continue
                dst = _layer_of(target)
                if dst == src or (src, dst) in ALLOWED_PEERS:
                    continue
                if LAYER[dst] >= LAYER[src]:
                    bad.append(f"{rel}:{node.lineno} imports {target} ({src} may not import {dst})")
    return bad


def test_no_layer_imports_a_higher_one_or_a_peer():
    bad = upward_imports()
    assert not bad, "layers point one way (docs/architecture.md):\n" + "\n".join(bad)


def test_the_direction_check_catches_what_the_code_used_to_do():
    import ast
    from pathlib import Path

    then = [  # analysis/commands.py took UsageError from the CLI; control/loop.py the window rule from analysis;
        # rig/sim.py the model from control (all inside or outside functions)
        (
            Path("analysis/commands.py"),
            ["smatui", "analysis"],
            ast.parse("def f():\n    from ..cli import UsageError\n"),
        ),
        (Path("control/loop.py"), ["smatui", "control"], ast.parse("from ..analysis.cycles import window_c1\n")),
        (Path("rig/sim.py"), ["smatui", "rig"], ast.parse("import smatui.control.model\n")),
        (
            Path("cli/__init__.py"),
            ["smatui", "cli"],
            ast.parse("from .tui import cmd_tui\nfrom ..core import errors\n"),
        ),
    ]
    found = upward_imports(then)
    assert [f.split(":")[0] for f in found] == ["analysis/commands.py", "control/loop.py", "rig/sim.py"]


def test_lower_layers_never_print_nor_parse_arguments():
    import ast

    bad = []
    for rel, package, tree in _modules():
        if rel.parts[0] not in QUIET:
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print":
                bad.append(f"{rel}:{node.lineno} prints")
            if any(t.split(".")[0] == "argparse" for t in _imported(node, package)):
                bad.append(f"{rel}:{node.lineno} imports argparse")
    assert not bad, "only the front ends (cli, tui) print and parse arguments:\n" + "\n".join(bad)


def test_smatui_run_does_not_import_scipy_or_matplotlib(tmp_path):
    # Startup time: scipy and matplotlib cost about a second of imports; a plain run needs neither.
    code = (
        "import sys; from smatui.cli import main; "
        f"rc = main(['run', '--controller', 'C2', '--t-set', '140', '--bundle', 'B1', '--cycles', '1', "
        f"'--sessions', {str(tmp_path)!r}]); "
        "print(rc, sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'matplotlib'}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "0 []"
