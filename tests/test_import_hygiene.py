"""The core never imports Textual: only smatui.tui (and the CLI that starts it) may."""

import subprocess
import sys

import pytest

CORE = [
    "smatui.control.loop", "smatui.control.calibration", "smatui.rig.sim", "smatui.rig.factory", "smatui.rig.serial_rig",
    "smatui.rig.emulated", "smatui.store.session", "smatui.store.bundles", "smatui.analysis.report",
    "smatui.analysis.commands", "smatui.analysis.lift", "smatui.procedures.fatigue", "smatui.procedures.lift",
    "smatui.procedures.checks", "smatui.vision.runner", "smatui.vision.video_track",
    "smatui.vision.board_calib", "smatui.procedures.bench", "smatui.procedures.demo",
]


@pytest.mark.parametrize("module", CORE)
def test_core_module_does_not_import_textual(module):
    code = f"import sys, {module}; bad = [m for m in sys.modules if m.split('.')[0] in ('textual', 'rich')]; print(bad)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_headless_cli_commands_do_not_load_textual():
    code = ("import sys; from smatui import cli; cli.build_parser(); "
            "print([m for m in sys.modules if m.startswith('textual')])")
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
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            if any(n.split(".")[0] == "h5py" for n in names):
                offenders.append(f"{path.relative_to(root)}:{node.lineno}")
    assert not offenders, "HDF5 belongs to smatui/store/: " + ", ".join(offenders)
