import os

import pytest

from smatui.rig import plant

# Set where no C compiler was at hand when smatui was installed: the plant then runs its Python version only,
# and the tests of the compiled one are skipped instead of failing.
PURE_PYTHON_ENV = "SMATUI_PURE_PYTHON_PLANT"


def require_compiled_plant_step():
    """The compiled plant step (smatui/rig/_plant_step.c), or a failure that says how to build it."""
    try:
        from smatui.rig import _plant_step
    except ImportError as exc:
        if os.environ.get(PURE_PYTHON_ENV) == "1":
            pytest.skip(f"{PURE_PYTHON_ENV}=1: the compiled plant step is not built here")
        pytest.fail(
            f"the compiled plant step is not built ({exc}): install with a C compiler present "
            f"(pip install -e '.[test]'), or set {PURE_PYTHON_ENV}=1 to test the Python version only"
        )
    assert plant._substeps is _plant_step.substeps, "plant.py does not use the compiled plant step it could import"
    return _plant_step


@pytest.fixture(params=["compiled", "python"])
def plant_substeps(request, monkeypatch):
    """Each version of the plant's inner loop in turn: the compiled one and plant.py's own."""
    if request.param == "python":
        monkeypatch.setattr(plant, "_substeps", plant._substeps_py)
    else:
        require_compiled_plant_step()
    return request.param
