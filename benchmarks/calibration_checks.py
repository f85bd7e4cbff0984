"""How often the calibration is accepted, and how biased the accepted models are.

Two sources, both with a known answer:
* planted: the paper's model driven by random PWM, white noise 0.3 degC (the truth is the paper's coefficients);
* the simulated rig: its plant is not linear and its thermocouple lags, so the reference is the rig's pinned
  output-error calibration (``SIM_NOMINAL_MODEL``), and the room is 24 degC.
For each source, method and run length: the share accepted, the median and range of T_amb and of alpha2 relative
to the reference, and the median held-out free-run error while heating; the refusals are counted by check.

Run: python3 benchmarks/calibration_checks.py [--seeds 6] [--minutes 3 10]
"""

import argparse
import collections
import tempfile
from pathlib import Path

import numpy as np

from smatui.control.calibration import calibrate, random_pwm_duties, synthetic_run
from smatui.control.generators import RandomPWMParams
from smatui.core.clock import VirtualClock
from smatui.core.model import ThermalModel
from smatui.procedures.calibration import fit_session, run_calibration
from smatui.rig.sim import SIM_NOMINAL_MODEL, SimulatedRig


def planted(minutes: float, seed: int, method: str):
    n = int(minutes * 300)
    duty = random_pwm_duties(n, duty_max=0.5, seed=seed)
    return calibrate(synthetic_run(ThermalModel.paper(), duty, 0.3, seed=seed + 1000), duty, method=method)


def simulated(minutes: float, seed: int, folder: Path) -> Path:
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=seed)
    _, _, path = run_calibration(
        rig, clock, folder / f"cal_{minutes:g}_{seed}.h5", params=RandomPWMParams(duration_s=minutes * 60.0), seed=seed
    )
    return path


def summarise(label: str, fits, ref: ThermalModel) -> None:
    acc = [f for f in fits if f.accepted]
    t_amb = np.array([f.model.t_amb_c for f in fits])
    a2 = np.array([100 * (f.model.alpha2 / ref.alpha2 - 1) for f in fits])
    err = np.array([f.free_run_rmse_heating_c for f in fits if f.free_run_rmse_heating_c is not None])
    why = collections.Counter(c.name for f in fits for c in f.checks if not c.ok)
    print(
        f"{label:34s} {len(acc):2d}/{len(fits):<2d} accepted  T_amb median {np.median(t_amb):7.1f} "
        f"[{t_amb.min():8.1f}, {t_amb.max():8.1f}] (ref {ref.t_amb_c:.1f})  alpha2 {np.median(a2):+6.1f} % "
        f"[{a2.min():+6.1f}, {a2.max():+6.1f}]  rmse heating {np.median(err):5.2f}  refused by {dict(why) or '-'}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--minutes", type=float, nargs="+", default=[3.0, 10.0])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for minutes in args.minutes:
            for method in ("output_error", "equation_error"):
                fits = [planted(minutes, s, method) for s in range(args.seeds)]
                summarise(f"planted {minutes:g} min {method}", fits, ThermalModel.paper())
            paths = [simulated(minutes, s, Path(tmp)) for s in range(args.seeds)]
            for method in ("output_error", "equation_error"):
                fits = [fit_session(p, method=method) for p in paths]
                summarise(f"sim rig {minutes:g} min {method}", fits, SIM_NOMINAL_MODEL)


if __name__ == "__main__":
    main()
