"""`smatui demo` input checks: one line on stderr, exit 2, nothing run."""

from smatui.cli import main


def test_negative_seed_is_refused(tmp_path, capsys):
    folder = tmp_path / "demo"
    assert main(["demo", "--sessions", str(folder), "--seed", "-1", "--json"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err.startswith("smatui: error: argument --seed: -1 is out of range: use 0 to ")
    assert len(out.err.strip().splitlines()) == 1
    assert not folder.exists() or not any(folder.iterdir())
