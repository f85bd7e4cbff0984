"""Wall and CPU time of a 14-trial paper-grid campaign (100 cycles) on the simulated rig, with two workers.

Target (issue 14, section 5 "Fast enough to plan with"): under 10 s of wall time on a two-core machine.
Prints the whole campaign's wall and CPU time (this process and its workers), each trial's own wall and CPU
time in its worker, and the end-of-campaign status with its analysis (the fits and their bootstrap), timed
again on its own.   Run: python benchmarks/campaign_time.py [--workers 2] [--cycles 100] [--grid paper]
"""

import argparse
import resource
import tempfile
import time
from pathlib import Path

from smatui.procedures import campaign
from smatui.procedures.campaign import runner

_run_job = campaign.run_job


def timed_job(job: campaign.TrialJob) -> dict:
    """run_job, with the trial's own wall and CPU time in its worker (module level: the pool pickles it)."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = _run_job(job)
    out["wall_s"], out["cpu_s"] = time.perf_counter() - w0, time.process_time() - c0
    return out


def _children_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cycles", type=int, default=100)
    ap.add_argument("--grid", default="paper")
    args = ap.parse_args()
    runner.run_job = timed_job  # the campaign's pool and its one-at-a-time path both call it by this name
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        campaign.new_campaign("bench", folder, grid=args.grid, cycles=args.cycles, seed=0)
        done_at: list[float] = []
        w0, c0, k0 = time.perf_counter(), time.process_time(), _children_cpu_s()
        run = campaign.run_campaign(
            folder, "bench", workers=args.workers, on_trial=lambda o: done_at.append(time.perf_counter())
        )
        wall, cpu, cpu_children = time.perf_counter() - w0, time.process_time() - c0, _children_cpu_s() - k0
        a0, ac0 = time.perf_counter(), time.process_time()
        status = campaign.campaign_status(folder, campaign.load_plan(folder, "bench"))
        analysis_wall, analysis_cpu = time.perf_counter() - a0, time.process_time() - ac0
    by_index = {t.trial.index: t for t in run.status.trials}
    print("trial  ctrl  T_SET   rig-s   wall-s  cpu-s  rig-s/cpu-s")
    for out in sorted(run.ran, key=lambda o: o["index"]):
        st = by_index[out["index"]]
        print(
            f"{out['index']:5d}  {st.trial.controller:4s} {st.trial.t_set_c:5.0f}  {st.rig_s:7.0f}  "
            f"{out['wall_s']:6.2f}  {out['cpu_s']:5.2f}  {st.rig_s / out['cpu_s']:8.0f}"
        )
    trials_cpu = sum(o["cpu_s"] for o in run.ran)
    print(
        f"campaign: {len(run.ran)} trials, {run.status.rig_s_spent / 3600:.1f} rig-h, wall {wall:.2f} s, "
        f"CPU {cpu:.2f} s here + {cpu_children:.2f} s in workers (trials themselves {trials_cpu:.2f} s)"
    )
    if done_at:
        print(f"after the last trial: {w0 + wall - done_at[-1]:.2f} s wall (the final status with its analysis)")
    print(
        f"final status alone: wall {analysis_wall:.2f} s, CPU {analysis_cpu:.2f} s; recommended "
        f"{status.recommended_c} degC; target: whole campaign under 10 s wall"
    )


if __name__ == "__main__":
    main()
