"""Coverage and bias of F_inf and its 95 % interval over planted per-cycle families (issue 12, section 1).

Families (tests/analysis/planted.py): white (rate 0.06, SD 0.03 N, 100 cycles), ar1 (the same with AR(1)
noise, rho 0.8), slow (rate 0.005: half the decay still ahead), short (10 cycles of a rate-0.05 decay),
outliers (dropped load cell for the last 5 cycles, a glitch cycle, a 6 N spike at cycle 1).

For each family: the share of trials whose status is ok, and over the ok trials the coverage of the
interval, the bias and worst error of F_inf and the mean half-width; then the same over every trial that
has numbers (what a reader ignoring the status would get).

Run: python3 benchmarks/fit_coverage.py [--repeats 200] [--seed 1] [--ci covariance|bootstrap] [--families ar1 ...]
"""

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "analysis"))
from planted import FAMILIES, family  # noqa: E402

from smatui.analysis.fits import fit_decay  # noqa: E402


def summary(rows):
    if not rows:
        return "      -        -        -        -"
    f, lo, hi, truth = (np.array(x) for x in zip(*rows))
    cover = np.mean((lo <= truth) & (truth <= hi))
    rel = f / truth - 1
    return f"{cover:7.1%}  {np.mean(rel):+7.2%}  {np.max(np.abs(rel)):7.2%}  {np.mean((hi - lo) / 2):7.3f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--ci", choices=("covariance", "bootstrap"), default="covariance")
    ap.add_argument("--families", nargs="+", choices=FAMILIES, default=list(FAMILIES))
    args = ap.parse_args()
    print(f"{args.repeats} repeats per family, seed {args.seed}, interval: {args.ci}")
    print(
        f"{'family':9s} {'ok':>6s} | {'cover':>7s}  {'bias':>7s}  {'max err':>7s}  {'half N':>7s} (ok trials)"
        f" | {'cover':>7s}  {'bias':>7s}  {'max err':>7s}  {'half N':>7s} (all with numbers) | statuses"
    )
    for name in args.families:
        rng = np.random.default_rng(args.seed)
        statuses, ok_rows, all_rows = Counter(), [], []
        t0 = time.perf_counter()
        for _ in range(args.repeats):
            v, y, truth = family(name, rng)
            f = fit_decay(v, y, ci=args.ci, n_boot=100)
            statuses[f.status] += 1
            if f.has_fit:
                row = (f.f_inf_n, *f.f_inf_ci_n, truth)
                all_rows.append(row)
                if f.ok:
                    ok_rows.append(row)
        ms = (time.perf_counter() - t0) / args.repeats * 1e3
        print(
            f"{name:9s} {len(ok_rows) / args.repeats:6.1%} | {summary(ok_rows)}            | {summary(all_rows)}"
            f"                     | {dict(statuses)} ({ms:.0f} ms/fit)"
        )


if __name__ == "__main__":
    main()
