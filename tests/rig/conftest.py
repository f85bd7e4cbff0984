import os

import pytest

from smatui.rig import plant, sim

# Set where no C compiler was at hand when smatui was installed: the simulated rig then runs its Python versions
# only, and the tests of the compiled ones are skipped instead of failing. SMATUI_PURE_PYTHON=1
# (smatui/core/hot_path.py) runs every Python version on purpose, so it skips them too.
PURE_PYTHON_ENV = "SMATUI_PURE_PYTHON_PLANT"
PURE_PYTHON_ENVS = (PURE_PYTHON_ENV, "SMATUI_PURE_PYTHON")


def require_compiled_simcore():
    """The simulated rig's compiled core (smatui/rig/_simcore.c), or a failure that says how to build it."""
    pure = [name for name in PURE_PYTHON_ENVS if os.environ.get(name) == "1"]
    if "SMATUI_PURE_PYTHON" in pure:
        pytest.skip("SMATUI_PURE_PYTHON=1: the simulated rig runs its Python versions")
    try:
        from smatui.rig import _simcore
    except ImportError as exc:
        if pure:
            pytest.skip(f"{PURE_PYTHON_ENV}=1: the compiled core of the simulated rig is not built here")
        pytest.fail(
            f"the compiled core of the simulated rig is not built ({exc}): install with a C compiler present "
            f"(pip install -e '.[test]'), or set {PURE_PYTHON_ENV}=1 to test the Python versions only"
        )
    assert plant._substeps is _simcore.substeps, "plant.py does not use the compiled substeps it could import"
    assert sim._readings is _simcore.readings, "sim.py does not use the compiled readings it could import"
    return _simcore


@pytest.fixture(params=["compiled", "python"])
def simcore(request, monkeypatch):
    """Each version of the simulated rig's numeric core in turn: the compiled one and the Python one."""
    if request.param == "python":
        monkeypatch.setattr(plant, "_substeps", plant._substeps_py)
        monkeypatch.setattr(sim, "_readings", sim._readings_py)
    else:
        require_compiled_simcore()
    return request.param
