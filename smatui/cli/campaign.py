"""`smatui campaign new|status|run`: the CLI face of ``procedures.campaign``.

Errors a user can cause print one line and exit 2; a campaign that stops on a failed trial exits 1.
"""

from __future__ import annotations

from .common import (
    DEFAULT_SESSIONS,
    EXIT_OK,
    EXIT_RUN_FAILED,
    Interlock,
    UsageError,
    add_override_arg,
    add_param,
    announce,
    parse_speed,
    print_json,
    usage_errors,
)


def add_parser(sub) -> None:
    from ..rig.factory import RIG_KINDS

    camp = sub.add_parser("campaign", help="plan, run and follow a campaign of fatigue trials")
    verbs = camp.add_subparsers(dest="campaign_command", parser_class=type(camp))
    new = verbs.add_parser("new", help="write a campaign plan (TOML) in the sessions folder")
    new.add_argument("name", help="campaign name (a plain name such as paper14)")
    new.add_argument("--grid", default="paper", help="'paper' (the paper's 14 trials) or temperatures T1,T2,... degC")
    new.add_argument("--controllers", default="C1,C2", help="input generators, e.g. C1,C2 (default) or C2")
    add_param(new, "--cycles", "cycles", help="cycles per trial")
    new.add_argument(
        "--adaptive",
        action="store_true",
        help="choose each next T_SET from the data (docs/campaigns.md); stops trials once F_inf settles",
    )
    add_param(new, "--seed", "seed", help="seed of the simulated bundles' draws")
    new.add_argument("--sessions", default=DEFAULT_SESSIONS, help="sessions folder (default: sessions/)")
    new.add_argument("--json", action="store_true", help="print the plan as JSON")
    st = verbs.add_parser("status", help="done, running, next, rig time and the current recommendation")
    st.add_argument("name")
    st.add_argument("--sessions", default=DEFAULT_SESSIONS)
    st.add_argument("--json", action="store_true")
    run = verbs.add_parser("run", help="run the next trials (on a real rig: one, then the hot swap)")
    run.add_argument("name")
    run.add_argument("--rig", choices=RIG_KINDS, default="sim", help="rig backend (default: sim)")
    run.add_argument("--port", help="serial port of the board (--rig serial)")
    add_param(run, "--speed", "speed", type=parse_speed, default=None, default_text="max")
    add_param(run, "--workers", "jobs", help="simulated grid campaigns: trials run at once in worker processes")
    run.add_argument("--sessions", default=DEFAULT_SESSIONS)
    run.add_argument("--json", action="store_true", help="print one JSON object with the outcome")
    add_override_arg(run)
    camp.set_defaults(handler=cmd_campaign)


def cmd_campaign(args) -> int:
    from ..procedures.bench import BenchError
    from ..procedures.campaign import CampaignError

    verbs = {"new": _new, "status": _status, "run": _run}
    if args.campaign_command not in verbs:
        raise UsageError("campaign needs a verb: new, status or run (see 'smatui campaign --help')")
    with usage_errors(CampaignError, BenchError, ValueError):
        return verbs[args.campaign_command](args)


def _new(args) -> int:
    from ..procedures.campaign import new_campaign, plan_path

    plan = new_campaign(
        args.name,
        args.sessions,
        grid=args.grid,
        controllers=args.controllers.split(","),
        cycles=args.cycles,
        adaptive=args.adaptive,
        seed=args.seed,
    )
    if args.json:
        print_json({**plan.to_doc(), "plan_file": str(plan_path(args.sessions, plan.name))})
        return EXIT_OK
    what = "adaptive: trials are chosen as results come in" if plan.adaptive else f"{len(plan.trials)} trials"
    print(f"campaign {plan.name}: {what}, {plan.cycles} cycles each -> {plan_path(args.sessions, plan.name)}")
    if plan.trials:
        t = plan.trials[0]
        print(f"first: fit bundle {t.bundle} ({t.controller} at {t.t_set_c:g} degC)")
    return EXIT_OK


def _status_text(st) -> str:
    lines = [
        f"campaign {st.plan.name}: {len(st.done)} of {len(st.trials)} trials done"
        + (" (adaptive)" if st.plan.adaptive else "")
    ]
    for t in st.trials:
        extra = " (stopped early: F_inf settled)" if t.stopped_early else ""
        lines.append(
            f"  {t.trial.index:2d} {t.trial.controller} {t.trial.t_set_c:6g} degC  {t.state:8s} "
            f"{t.cycles_completed:3d} cycles  {t.rig_s / 3600:6.2f} rig-h{extra}"
        )
    lines.append(f"rig time: {st.rig_s_spent / 3600:.2f} h spent, about {st.rig_s_left / 3600:.2f} h left")
    if st.recommended_c is not None:
        ci = f" [{st.recommended_ci_c[0]:g}, {st.recommended_ci_c[1]:g}]" if st.recommended_ci_c else ""
        lines.append(f"recommended: {st.recommended_c:g} degC{ci}")
    else:
        lines.append(f"recommended: none yet ({st.recommendation})")
    lines.append(st.next_line())
    return "\n".join(lines)


def _status(args) -> int:
    from ..procedures.campaign import campaign_status, load_plan

    st = campaign_status(args.sessions, load_plan(args.sessions, args.name))
    if args.json:
        print_json(st.to_json())
    else:
        print(_status_text(st))
    return EXIT_OK


def _next_trial_interlock(args):
    """On a real rig the next trial heats only a bundle whose hot-swap checks passed (or with --override), as
    `smatui run`; decided (the run service's ``prepare_heating``), and the heating summary said, before the port
    is opened. Returns the override (None: none given), which each trial's run service session asks again."""
    from ..procedures.campaign import TRIAL_HEATS, campaign_status, expected_trial_s, load_plan
    from ..procedures.interlocks import InterlockError, heating_summary, parse_override
    from ..procedures.run_service import prepare_heating
    from ..store.bundles import BundleRegistry
    from ..store.session import SessionError

    if args.rig == "sim":
        if args.override:
            raise UsageError("--override is for a real rig (--rig serial or emulated): the simulated rig needs none")
        return None
    st = campaign_status(args.sessions, load_plan(args.sessions, args.name), analyse=False)
    nxt = st.next_trial
    if nxt is None:
        return None
    with usage_errors(InterlockError, SessionError):
        override = parse_override(args.override) if args.override else None
        plan = prepare_heating(
            nxt.bundle, BundleRegistry(args.sessions), rig_kind=args.rig, what=TRIAL_HEATS, override=override
        )
    if plan.refusal is not None:
        raise UsageError(plan.refusal)
    done = st.trials[nxt.index - 1].cycles_completed if nxt.index <= len(st.trials) else 0
    cycles = nxt.planned_cycles(st.plan.cycles) - done
    summary = heating_summary(
        bundle=nxt.bundle,
        controller=nxt.controller,
        t_set_c=nxt.t_set_c,
        cycles=cycles,
        expected_s=expected_trial_s(nxt.controller, nxt.t_set_c, cycles),
        model_source="the bundle's accepted calibration, else the rig's nominal model",
        rig_kind=args.rig,
    )
    announce(f"campaign {st.plan.name} trial {nxt.index}: {summary}", Interlock({}, plan.interlock_warning))
    return override


def run_json(run, rig: str) -> dict:
    """The `smatui campaign run --json` contract."""
    from ..procedures.campaign import plant_recommended_c

    st = run.status
    doc = {
        "campaign": st.plan.name,
        "trials": [t.to_json() for t in st.trials],
        "rig_hours": round(st.rig_s_spent / 3600.0, 3),
        "recommended_c": st.recommended_c,
        "recommended_ci_c": list(st.recommended_ci_c) if st.recommended_ci_c else None,
        "recommendation": st.recommendation,
        "ran": [o["index"] for o in run.ran],
        "finished": st.finished,
        "stopped_for": run.stopped_for or None,
        "next": None
        if st.next_trial is None
        else {
            "index": st.next_trial.index,
            "bundle": st.next_trial.bundle,
            "controller": st.next_trial.controller,
            "t_set_c": st.next_trial.t_set_c,
            "keeps_bundle": st.next_keeps_bundle,
            "cycles_planned": st.next_trial.planned_cycles(st.plan.cycles),
        },
    }
    if rig == "sim":
        doc["plant_recommended_c"] = plant_recommended_c(st)
    return doc


def _run(args) -> int:
    from ..procedures.campaign import run_campaign

    if args.rig != "sim" and args.speed not in (None, 1.0):
        raise ValueError(f"--speed only applies to the simulated rig; the {args.rig} rig runs in real time")
    if args.workers < 1:
        raise ValueError("--workers must be at least 1")

    override = _next_trial_interlock(args)

    def one(job):  # a real rig's trial, in this process (looked up when it runs)
        from ..procedures.campaign import run_job

        return run_job(job)

    def progress(out: dict) -> None:
        if not args.json:
            print(
                f"trial {out['index']}: {out['status']} ({out['reason']}), {out['cycles']} cycles -> {out['session']}",
                flush=True,
            )

    run = run_campaign(
        args.sessions,
        args.name,
        rig=args.rig,
        speed=args.speed,
        port=args.port,
        workers=args.workers,
        on_trial=progress,
        run_one=None if args.rig == "sim" else one,
        override=override,
    )
    failed = any(o["status"] == "fault" for o in run.ran) or any(t.state == "damaged" for t in run.status.trials)
    if args.json:
        print_json(run_json(run, args.rig))
    else:
        print(_status_text(run.status))
        if run.stopped_for:
            print(run.stopped_for)
    return EXIT_RUN_FAILED if failed else EXIT_OK
