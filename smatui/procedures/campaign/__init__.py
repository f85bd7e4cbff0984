"""A campaign: the trials that answer "which T_SET gives the longest life", planned, run and resumed.

The plan is a TOML file in the sessions folder (``<sessions>/<NAME>.campaign.toml``): the trials in order,
the bundle each needs and the seed of the simulated bundles' draws. The trials' sessions go to
``<sessions>/<NAME>/`` with names ``tNN_<controller>_<T>C.h5`` (resumed pieces ``..._r1.h5``, ``_r2``...).
What has been done is never stored twice: the status is read from those session files, so a campaign killed
at any point goes on where it stopped (a trial cut short resumes at its next cycle, ``procedures.resume``).

Adaptive campaigns (``adaptive = true``) hold only the trials chosen so far; after each trial the next T_SET
comes from ``analysis.adaptive`` and is appended to the plan. They stop every trial once F_inf has settled
(``analysis.stopping``).

On the simulated rig the campaign runs every trial it can (independent grid trials in parallel worker
processes); on a real rig it runs one trial and stops for the hot swap: "fit bundle X next".

The package, one job a module:

- ``plan``: the plan's dataclasses and its TOML file (``new_campaign``, ``save_plan``, ``load_plan``);
- ``status``: each trial's status read from its session files, and the ``CampaignStatus`` dataclass;
- ``choose``: the analysis, the next trial (the adaptive choice) and the simulated plant's own answer;
- ``runner``: one trial as a job (a run service session), and ``run_campaign`` with its pool of worker processes.

Each trial is a run service session (``procedures.run_service``), as ``smatui run``'s. The names the front ends
use are imported here. A test that replaces one replaces it in the module that looks it up (``runner.run_job``
for ``run_campaign``, ``run_service.run_trial`` for a trial).
"""

from .choose import (
    EXTENDABLE_FIT_STATUSES,
    ROUGH_FIT_STATUSES,
    adaptive_controller,
    campaign_status,
    plant_recommended_c,
)
from .plan import (
    PAPER_GRID,
    PLAN_FORMAT,
    PLAN_SUFFIX,
    PLAN_VERSION,
    CampaignError,
    CampaignPlan,
    PlannedTrial,
    load_plan,
    new_campaign,
    parse_grid,
    plan_path,
    save_plan,
    trial_dir,
)
from .runner import TRIAL_HEATS, CampaignRun, TrialJob, run_campaign, run_job, sim_bundle_key
from .status import CampaignStatus, TrialStatus, expected_trial_s, next_piece_path, trial_status

__all__ = [
    "EXTENDABLE_FIT_STATUSES",
    "PAPER_GRID",
    "PLAN_FORMAT",
    "PLAN_SUFFIX",
    "PLAN_VERSION",
    "ROUGH_FIT_STATUSES",
    "TRIAL_HEATS",
    "CampaignError",
    "CampaignPlan",
    "CampaignRun",
    "CampaignStatus",
    "PlannedTrial",
    "TrialJob",
    "TrialStatus",
    "adaptive_controller",
    "campaign_status",
    "expected_trial_s",
    "load_plan",
    "new_campaign",
    "next_piece_path",
    "parse_grid",
    "plan_path",
    "plant_recommended_c",
    "run_campaign",
    "run_job",
    "save_plan",
    "sim_bundle_key",
    "trial_dir",
    "trial_status",
]
