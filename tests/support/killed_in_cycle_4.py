"""Child process of the crash tests: runs a campaign or `smatui run` and SIGKILLs itself in cycle 4.

    python killed_in_cycle_4.py campaign SESSIONS NAME        # run_campaign(SESSIONS, NAME)
    python killed_in_cycle_4.py run SESSIONS [OPTION ...]     # smatui run --sessions SESSIONS OPTION ...

After cycle 3 it waits a little over the session writer's one-second flush interval, so cycles 1-3 are on
disk as they would be on a real rig (the virtual clock would otherwise outrun the writer); it dies in cycle
4's cool-down (phase 3).
"""

import os
import signal
import sys
import time

from smatui.control.listener import RunListener
from smatui.procedures import fatigue


class Killer(RunListener):
    def on_cycle(self, summary):
        if summary.cycle == 3:
            time.sleep(1.2)

    def on_step(self, rec):
        if rec.cycle == 4 and rec.phase == 3:
            os.kill(os.getpid(), signal.SIGKILL)


def killed_run_trial(*args, **kwargs):
    return REAL_RUN_TRIAL(*args, **{**kwargs, "listener": Killer()})


REAL_RUN_TRIAL = fatigue.run_trial


def main(argv: list[str]) -> None:
    mode, sessions, *rest = argv
    if mode == "campaign":
        from smatui.procedures import run_service
        from smatui.procedures.campaign import runner

        run_service.run_trial = killed_run_trial  # where the campaign's trials (run service sessions) look it up
        runner.run_campaign(sessions, rest[0])
    elif mode == "run":
        from smatui.cli import main as smatui

        fatigue.run_trial = killed_run_trial
        smatui(["run", "--sessions", sessions, *rest])
    else:
        raise SystemExit(f"unknown mode {mode!r}: use campaign or run")


if __name__ == "__main__":
    main(sys.argv[1:])
