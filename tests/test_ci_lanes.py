"""README shows the test commands .ci/run runs, word for word, the fast lane first."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _pytest_commands(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if " -m pytest " in line and not line.lstrip().startswith("#")]


def test_readme_shows_the_commands_ci_runs():
    ci = _pytest_commands((REPO / ".ci" / "run").read_text())
    readme = _pytest_commands((REPO / "README.md").read_text())
    assert len(ci) == 3 and set(ci) == set(readme), (ci, readme)
    assert readme[0] == ci[0] == '.venv/bin/python -m pytest -q -n auto -m "not slow"'  # the quick start's command
    assert "SMATUI_PURE_PYTHON=1 " + ci[0] in ci and ci[-1].endswith("-m slow")
