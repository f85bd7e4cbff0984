"""Does the report recover the simulated plant's own maximum-life temperature, whatever the bundle draw?

For each seed: the demo's 14-trial campaign (`smatui demo --seed S --no-lift`, in-process), the report's
curve rule on it, the plant's own answer (its noise-free curve read by the same rule), and the paper
rule for comparison. Target: |recommended - plant| <= 10 degC on every seed.

Run: python3 benchmarks/maxlife_seeds.py [--seeds 1 2 3 4 5] [--cycles 100] [--jobs 2]
"""

import argparse
import tempfile
import time
from pathlib import Path

from smatui.analysis.report import analyse
from smatui.analysis.sessions import load_trials
from smatui.procedures.demo import compare_with_plant, run_demo_trials

TARGET_C = 10.0


def one_seed(seed: int, cycles: int, jobs: int, root: Path) -> dict:
    folder = root / f"seed{seed}"
    folder.mkdir()
    results = run_demo_trials(folder, cycles, jobs, seed=seed)
    trials, _, _ = load_trials([r.session for r in results], protocols=("fatigue",))
    t0 = time.perf_counter()
    report = analyse(trials)
    analyse_s = time.perf_counter() - t0
    cmp = compare_with_plant(report)
    paper = analyse(trials, rule="paper").max_life.recommended_c
    return {
        "seed": seed,
        "rec": cmp.recommended_c,
        "ci": cmp.recommended_ci_c,
        "plant": cmp.plant_recommended_c,
        "paper": paper,
        "suspects": [Path(s).stem for s in report.suspect_sessions],
        "status": report.curve.status,
        "analyse_s": analyse_s,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--cycles", type=int, default=100)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    print(
        f"{'seed':>4} {'curve C':>8} {'95% CI C':>12} {'plant C':>8} {'diff':>6} {'paper C':>8} {'analyse s':>9}  "
        "suspects"
    )
    worst = 0.0
    with tempfile.TemporaryDirectory() as d:
        for seed in args.seeds:
            r = one_seed(seed, args.cycles, args.jobs, Path(d))
            diff = None if r["rec"] is None or r["plant"] is None else r["rec"] - r["plant"]
            worst = max(worst, abs(diff) if diff is not None else float("inf"))
            ci = f"[{r['ci'][0]:g}, {r['ci'][1]:g}]" if r["ci"] else "-"
            rec = f"{r['rec']:g}" if r["rec"] is not None else r["status"]
            print(
                f"{seed:>4} {rec:>8} {ci:>12} {r['plant']!s:>8} {diff if diff is not None else '-'!s:>6} "
                f"{r['paper']!s:>8} {r['analyse_s']:>9.2f}  {', '.join(r['suspects']) or '-'}",
                flush=True,
            )
    print(
        f"worst |recommended - plant| = {worst:g} degC (target <= {TARGET_C:g}): "
        f"{'PASS' if worst <= TARGET_C else 'FAIL'}"
    )


if __name__ == "__main__":
    main()
