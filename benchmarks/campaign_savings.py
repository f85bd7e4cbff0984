"""Rig time of the paper's grid against an adaptive campaign, over bundle-draw seeds, on the simulated rig.

For each seed: the 14-trial paper grid and the adaptive campaign (docs/campaigns.md), both at --speed max;
prints each one's rig-hours and recommended temperature beside the simulated plant's own answer.
Goal (issue 14): both within 10 degC of the plant's answer in every seed, adaptive at most 30 % of the grid's
rig-hours.   Run: python benchmarks/campaign_savings.py [--seeds 10] [--first-seed 0] [--workers 2] [--cycles 100]
"""

import argparse
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

from smatui.procedures.campaign import new_campaign, plant_recommended_c, run_campaign


def one_seed(job: tuple) -> dict:
    seed, cycles, folder = job
    out = {"seed": seed}
    for kind in ("grid", "adaptive"):
        t0 = time.perf_counter()
        new_campaign(kind, folder, adaptive=kind == "adaptive", seed=seed, cycles=cycles)
        run = run_campaign(folder, kind, workers=1)
        st = run.status
        out[kind] = {
            "rig_h": st.rig_s_spent / 3600.0,
            "rec_c": st.recommended_c,
            "ci_c": st.recommended_ci_c,
            "trials": len(st.trials),
            "early": sum(t.stopped_early for t in st.trials),
            "wall_s": time.perf_counter() - t0,
            "plant_c": plant_recommended_c(st),
            "stopped_for": run.stopped_for,
            "why": st.next_why,
            "temps": [t.trial.t_set_c for t in st.trials],
        }
    return out


def _fmt(x) -> str:
    return "none" if x is None else f"{x:g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=10, help="how many bundle-draw seeds (default 10)")
    ap.add_argument("--first-seed", type=int, default=0, help="the first of them (default 0)")
    ap.add_argument("--workers", type=int, default=2, help="seeds run at once (default 2)")
    ap.add_argument("--cycles", type=int, default=100)
    args = ap.parse_args()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        jobs = [(seed, args.cycles, f"{d}/s{seed}") for seed in range(args.first_seed, args.first_seed + args.seeds)]
        with ProcessPoolExecutor(args.workers) as pool:
            rows = list(pool.map(one_seed, jobs))
    print("seed  grid_h  grid_C  adapt_h  share  adapt_C  trials  early  plant_C  grid-plant  adapt-plant")
    shares, ok, adapt_ok, grid_ok = [], 0, 0, 0
    for r in rows:
        g, a = r["grid"], r["adaptive"]
        plant = g["plant_c"] if g["plant_c"] is not None else a["plant_c"]
        share = a["rig_h"] / g["rig_h"]
        shares.append(share)
        dg = None if plant is None or g["rec_c"] is None else g["rec_c"] - plant
        da = None if plant is None or a["rec_c"] is None else a["rec_c"] - plant
        ok += dg is not None and da is not None and abs(dg) <= 10 and abs(da) <= 10 and share <= 0.30
        adapt_ok += da is not None and abs(da) <= 10 and share <= 0.30
        grid_ok += dg is not None and abs(dg) <= 10
        print(
            f"{r['seed']:4d}  {g['rig_h']:6.2f}  {_fmt(g['rec_c']):>6}  {a['rig_h']:7.2f}  {share:5.0%}  "
            f"{_fmt(a['rec_c']):>7}  {a['trials']:6d}  {a['early']:5d}  {_fmt(plant):>7}  {_fmt(dg):>10}  "
            f"{_fmt(da):>11}"
        )
        print(
            f"      adaptive T_SET {a['temps']}: {a['why']}"
            + (f"; stopped: {a['stopped_for']}" if a["stopped_for"] else "")
        )
    print(
        f"adaptive rig time: median {statistics.median(shares):.0%} of the grid's (max {max(shares):.0%}); "
        f"seeds meeting the goal (both within 10 degC of the plant, adaptive <= 30 %): {ok} of {len(rows)}; "
        f"wall {time.perf_counter() - t0:.0f} s"
    )
    print(
        f"of them: adaptive within 10 degC and <= 30 % in {adapt_ok} of {len(rows)}; "
        f"grid within 10 degC in {grid_ok} of {len(rows)}"
    )
    if all(r["grid"]["plant_c"] is None for r in rows):
        print("note: the plant's own answer needs the maximum-life analysis' plant curve (procedures.demo); not found")


if __name__ == "__main__":
    main()
