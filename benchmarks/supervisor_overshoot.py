"""How far the wire overshoots T_SET when the supervisor's model underpredicts heating.

The supervisor allows u* = (T_SET' - a1*T - a3)/a2: a model whose a2 is x % too small (it thinks the heater heats
less than it does) allows more duty than the wire can take. Each row runs C1 trials on the simulated rig (its plant
is not linear, and its thermocouple lags) with the rig's calibrated model, a2 scaled by (1 - x), and reports the
overshoot of the measured temperature (what the session shows) and of the wire itself (the plant's own state), as
the worst over cycles, seeds and T_SET values. The paper's own model is run too, for comparison.
Beside it: what the calibration checks would see of that model on a 10-minute random-PWM run of the same rig
(free-run error while heating, median peak error, worst peak underprediction), so a check bound reads as an overshoot.
The last rows are the two fits of that run itself, with the checks' verdict.

Run: python3 benchmarks/supervisor_overshoot.py [--cycles 3] [--seeds 3] [--t-set 120 150 180] [--gamma 0.15]
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from smatui.control.calibration import calibrate, free_run_rmse_heating, peak_errors
from smatui.control.generators import RandomPWMParams
from smatui.core.clock import VirtualClock
from smatui.core.model import ThermalModel
from smatui.procedures.calibration import run_calibration
from smatui.procedures.fatigue import TrialSpec, run_trial
from smatui.rig.sim import SIM_NOMINAL_MODEL, SimulatedRig
from smatui.store.session import read_session


def overshoot(model: ThermalModel, t_set_c: float, seed: int, cycles: int, gamma: float, folder: Path, tag: str):
    """(measured overshoot, wire overshoot) in degC over one C1 trial: max temperature minus T_SET."""
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=seed)
    wire_max = [-np.inf]

    def on_step(_rec) -> None:
        wire_max[0] = max(wire_max[0], rig.wires[0].state.temp_c)

    spec = TrialSpec("C1", t_set_c, cycles, "BENCH", gamma=gamma, seed=seed)
    _, path = run_trial(spec, rig, clock, model, folder / f"{tag}_{t_set_c:g}_{seed}.h5", on_step=on_step)
    measured = float(np.nanmax(read_session(path).samples["temp_c"][:, 0]))
    return measured - t_set_c, wire_max[0] - t_set_c


def calibration_run(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=0)
    _, _, path = run_calibration(rig, clock, folder / "cal.h5", params=RandomPWMParams(duration_s=600.0))
    s = read_session(path).samples
    return s["temp_c"][:, 0].astype(float), s["u"].astype(float)


def what_the_checks_see(model: ThermalModel, temp: np.ndarray, duty: np.ndarray) -> tuple[float, float, float]:
    err = peak_errors(model, temp, duty, model.dt_s)
    return free_run_rmse_heating(model, temp, duty), float(np.median(err)), float(max(0.0, -err.min()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--t-set", type=float, nargs="+", default=[120.0, 150.0, 180.0])
    ap.add_argument("--gamma", type=float, default=0.15)
    ap.add_argument(
        "--errors",
        type=float,
        nargs="+",
        default=[-20, -10, 0, 10, 20, 30, 40, 50],
        help="heating underprediction in percent (a2 scaled by 1 - x/100); negative overpredicts",
    )
    args = ap.parse_args()
    base = SIM_NOMINAL_MODEL
    rows = [(f"{x:+.0f} %", ThermalModel(base.a1, base.a2 * (1 - x / 100.0), base.a3, base.dt_s)) for x in args.errors]
    paper = ThermalModel.paper()
    rows.append((f"paper ({100 * (1 - paper.a2 / base.a2):+.0f} %)", paper))
    print(
        f"C1, {args.cycles} cycles, gamma {args.gamma:g}, seeds 0-{args.seeds - 1}, T_SET {args.t_set}; "
        f"base model: the simulated rig's calibration (alpha2 {base.alpha2:.1f} degC/s)"
    )
    print(
        f"{'a2 underpredicted by':>36} {'measured overshoot degC':>24} {'wire overshoot degC':>20}   "
        f"{'calibration checks see, degC':>30}"
    )
    print(
        f"{'':>36} {'mean':>11} {'worst':>12} {'mean':>9} {'worst':>10}   {'rmse heating':>12} {'peak median':>11} "
        f"{'worst under':>11}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        temp, duty = calibration_run(Path(tmp))
        for method in ("output_error", "equation_error"):
            fit = calibrate(temp, duty, method=method)
            verdict = "accepted" if fit.accepted else "refused"
            rows.append((f"{method} fit ({100 * (1 - fit.model.a2 / base.a2):+.0f} %, {verdict})", fit.model))
        for label, model in rows:
            res = np.array(
                [
                    overshoot(model, t, s, args.cycles, args.gamma, Path(tmp), label.split()[0])
                    for t in args.t_set
                    for s in range(args.seeds)
                ]
            )
            rmse, peak, under = what_the_checks_see(model, temp, duty)
            print(
                f"{label:>36} {res[:, 0].mean():11.1f} {res[:, 0].max():12.1f} {res[:, 1].mean():9.1f} "
                f"{res[:, 1].max():10.1f}   {rmse:12.2f} {peak:11.2f} {under:11.2f}"
            )


if __name__ == "__main__":
    main()
