"""The TUI warns when a trial's T_SET lies far above what the bundle's calibration saw."""

from smatui.core.model import ThermalModel
from smatui.tui.app import SmaApp

from .conftest import RigBox, make_settings, register, text


async def test_fatigue_setup_warns_when_the_model_is_extrapolated(tmp_path):
    model = {**ThermalModel.paper().to_dict(), "t_max_seen_c": 110.0, "accepted": True}
    register(tmp_path, model=model, state="calibrated")
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 44)) as pilot:
        app.open_step("fatigue", "B01")
        await pilot.pause()
        inp = app.screen.query_one("#t-set")
        inp.value = "170"
        await pilot.pause()
        line = text(app.screen.query_one("#model-line"))
        assert "extrapolated" in line and "ceiling of 170 degC" in line
        inp.value = "120"
        await pilot.pause()
        assert "extrapolated" not in text(app.screen.query_one("#model-line"))
