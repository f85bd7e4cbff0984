"""The campaign plan: its dataclasses, and reading and writing its TOML file in the sessions folder.

The plan is ``<sessions>/<NAME>.campaign.toml``: the trials in order, the bundle each needs and the seed of the
simulated bundles' draws (``format = "smatui-campaign"``). ``new_campaign`` checks the request and writes a new
plan, ``save_plan`` writes one atomically, ``load_plan`` reads one back; the trials' sessions go to
``trial_dir`` (``<sessions>/<NAME>/``).
"""

from __future__ import annotations

import os
import tempfile
import tomllib
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from ...analysis.adaptive import AdaptiveRule
from ...analysis.stopping import StopRule
from ...control.generators import CONTROLLERS
from ...core import limits
from ...store.session import SessionError, check_plain_name
from ...store.toml_write import dumps
from ..fatigue import TrialError, TrialSpec

PLAN_FORMAT = "smatui-campaign"
PLAN_VERSION = 1
PLAN_SUFFIX = ".campaign.toml"
PAPER_GRID = (
    ("C1", (100.0, 118.0, 130.0, 140.0, 160.0, 175.0, 200.0, 230.0)),
    ("C2", (100.0, 120.0, 140.0, 160.0, 190.0, 220.0)),
)


class CampaignError(TrialError):
    """A campaign cannot be planned, read or run as asked (exit status 2 on the CLI)."""


@dataclass
class PlannedTrial:
    index: int  # 1-based order
    controller: str
    t_set_c: float
    bundle: str
    chosen_by: str = "plan"  # 'plan', or 'adaptive' with the reason in ``why``
    why: str = ""
    cycles: int | None = None  # this trial's cycles when an adaptive campaign extended it (None: the plan's)
    extended_why: str = ""

    def planned_cycles(self, plan_cycles: int) -> int:
        return plan_cycles if self.cycles is None else self.cycles

    def stem(self) -> str:
        return f"t{self.index:02d}_{self.controller}_{self.t_set_c:g}C"


@dataclass
class CampaignPlan:
    name: str
    cycles: int = 100
    seed: int = 0
    adaptive: bool = False
    stop_when_settled: bool = False
    controllers: list[str] = field(default_factory=lambda: list(CONTROLLERS))
    grid: str = "paper"
    trials: list[PlannedTrial] = field(default_factory=list)
    created_utc: str = ""
    rule: AdaptiveRule = field(default_factory=AdaptiveRule)

    def bundle_for(self, index: int, controller: str, t_set_c: float) -> str:
        return check_plain_name(f"{self.name}-{index:02d}-{controller}-{t_set_c:g}")

    def add_trial(self, controller: str, t_set_c: float, chosen_by: str = "plan", why: str = "") -> PlannedTrial:
        i = len(self.trials) + 1
        trial = PlannedTrial(i, controller, float(t_set_c), self.bundle_for(i, controller, t_set_c), chosen_by, why)
        self.trials.append(trial)
        return trial

    def stop_rule(self) -> StopRule | None:
        return StopRule() if self.stop_when_settled else None

    def to_doc(self) -> dict:
        rule = self.rule.to_dict()
        return {
            "format": PLAN_FORMAT,
            "format_version": PLAN_VERSION,
            "name": self.name,
            "created_utc": self.created_utc,
            "cycles": self.cycles,
            "seed": self.seed,
            "adaptive": self.adaptive,
            "stop_when_settled": self.stop_when_settled,
            "controllers": list(self.controllers),
            "grid": self.grid,
            **{f"adaptive_{k}": v for k, v in rule.items()},
            "trial": [
                {
                    "index": t.index,
                    "controller": t.controller,
                    "t_set_c": t.t_set_c,
                    "bundle": t.bundle,
                    "chosen_by": t.chosen_by,
                    "why": t.why,
                    **({"cycles": t.cycles, "extended_why": t.extended_why} if t.cycles is not None else {}),
                }
                for t in self.trials
            ],
        }

    @classmethod
    def from_doc(cls, doc: dict) -> CampaignPlan:
        if doc.get("format") != PLAN_FORMAT:
            raise CampaignError(f'not a smatui campaign plan (no format = "{PLAN_FORMAT}")')
        if int(doc.get("format_version", 0)) > PLAN_VERSION:
            raise CampaignError(
                f"campaign plan format {doc['format_version']} is newer than this smatui: upgrade smatui"
            )
        rule_keys = AdaptiveRule.__dataclass_fields__
        rule = {k[len("adaptive_") :]: v for k, v in doc.items() if k.startswith("adaptive_") and k[9:] in rule_keys}
        if "seeds_c" in rule:
            if not isinstance(rule["seeds_c"], list):
                raise CampaignError(
                    "the plan's adaptive_seeds_c must be a list of temperatures, e.g. [100, 115, 130, 145, 160]"
                )
            rule["seeds_c"] = tuple(rule["seeds_c"])  # each checked against its range by AdaptiveRule
        trials = [
            PlannedTrial(
                int(t["index"]),
                str(t["controller"]),
                limits.check("t_set_c", t["t_set_c"], f"trial {t.get('index', '?')}'s t_set_c"),
                str(t["bundle"]),
                str(t.get("chosen_by", "plan")),
                str(t.get("why", "")),
                limits.check("cycles", t["cycles"], f"trial {t.get('index', '?')}'s cycles")
                if t.get("cycles") is not None
                else None,
                str(t.get("extended_why", "")),
            )
            for t in doc.get("trial", [])
        ]
        return cls(
            name=str(doc["name"]),
            cycles=limits.check("cycles", doc["cycles"], "the plan's cycles"),
            seed=limits.check("seed", doc["seed"], "the plan's seed"),
            adaptive=bool(doc["adaptive"]),
            stop_when_settled=bool(doc.get("stop_when_settled", doc["adaptive"])),
            controllers=[str(c) for c in doc.get("controllers", CONTROLLERS)],
            grid=str(doc.get("grid", "")),
            trials=trials,
            created_utc=str(doc.get("created_utc", "")),
            rule=AdaptiveRule(**rule),
        )


def plan_path(sessions_dir: str | os.PathLike, name: str) -> Path:
    return Path(sessions_dir) / f"{name}{PLAN_SUFFIX}"


def trial_dir(sessions_dir: str | os.PathLike, name: str) -> Path:
    return Path(sessions_dir) / name


def parse_grid(grid: str, controllers: list[str]) -> list[tuple[str, float]]:
    """(controller, T_SET) pairs: 'paper' is the paper's 14 trials; 'T1,T2,...' runs each T on each controller."""
    if grid == "paper":
        return [(c, t) for c, temps in PAPER_GRID if c in controllers for t in temps]
    try:
        temps = [float(x) for x in grid.split(",") if x.strip()]
    except ValueError:
        raise CampaignError(f"--grid takes 'paper' or temperatures like 100,140,180, not '{grid}'") from None
    if not temps:
        raise CampaignError("--grid needs at least one temperature")
    try:  # before any trial is named after its temperature
        temps = [limits.check("t_set_c", t, "--grid temperature") for t in temps]
    except limits.LimitError as exc:
        raise CampaignError(str(exc)) from None
    return [(c, t) for c in controllers for t in temps]


def new_campaign(
    name: str,
    sessions_dir,
    *,
    grid: str = "paper",
    controllers=CONTROLLERS,
    cycles: int = 100,
    adaptive: bool = False,
    seed: int = 0,
    stop_when_settled: bool | None = None,
    rule: AdaptiveRule | None = None,
) -> CampaignPlan:
    """Write a new plan (refusing to overwrite one) and return it."""
    try:
        check_plain_name(name, "campaign name")
    except SessionError as exc:
        raise CampaignError(str(exc)) from None
    controllers = [c.strip().upper() for c in controllers]
    bad = [c for c in controllers if c not in CONTROLLERS]
    if bad or not controllers:
        raise CampaignError(f"unknown controller {', '.join(bad) or '(none)'}: use C1, C2 or C1,C2")
    try:  # the one table of ranges the CLI, the TUI and the importers share
        cycles = limits.check("cycles", cycles, "cycles")
        seed = limits.check("seed", seed, "seed")
    except limits.LimitError as exc:
        raise CampaignError(str(exc)) from None
    path = plan_path(sessions_dir, name)
    if path.exists():
        raise CampaignError(f"campaign {name} already exists ({path}): choose another name, or run it")
    plan = CampaignPlan(
        name=name,
        cycles=cycles,
        seed=seed,
        adaptive=adaptive,
        stop_when_settled=adaptive if stop_when_settled is None else stop_when_settled,
        controllers=controllers,
        grid="adaptive" if adaptive else grid,
        created_utc=datetime.now(UTC).isoformat(timespec="seconds"),
        rule=rule or AdaptiveRule(),
    )
    if not adaptive:
        for controller, t in parse_grid(grid, controllers):
            plan.add_trial(controller, t)
    for trial in plan.trials:
        TrialSpec(trial.controller, trial.t_set_c, cycles, trial.bundle).validate()
    save_plan(plan, sessions_dir)
    return plan


def save_plan(plan: CampaignPlan, sessions_dir) -> Path:
    """Write the plan atomically (a crash mid-write leaves the old plan)."""
    path = plan_path(sessions_dir, plan.name)
    text = "# smatui campaign plan: edit with care; trial sessions are in ./" + plan.name + "/\n" + dumps(plan.to_doc())
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{plan.name}-", suffix=".toml")
    except OSError as exc:
        raise CampaignError(
            f"cannot write the campaign plan {path} ({exc.strerror or exc}): check the folder"
        ) from None
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:  # a full disk, most likely: the plan before this write is still the one on disk
        Path(tmp).unlink(missing_ok=True)
        raise CampaignError(
            f"cannot write the campaign plan {path} ({exc.strerror or exc}): free some space, then run the "
            "campaign again; the plan as it was before is unchanged"
        ) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_plan(sessions_dir, name: str) -> CampaignPlan:
    path = plan_path(sessions_dir, name)
    if not path.is_file():
        raise CampaignError(f"no campaign {name} in {Path(sessions_dir)}: create it with 'smatui campaign new {name}'")
    try:
        return CampaignPlan.from_doc(tomllib.loads(path.read_text()))
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError) as exc:
        raise CampaignError(f"campaign plan {path} is unreadable ({exc}): restore it or start a new campaign") from None
