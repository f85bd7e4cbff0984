"""A procedure (checks, calibration, trial) in its own plain thread, with a bounded hand-over buffer.

The thread never touches widgets. It appends every control step to ``feed`` (a deque with maxlen, so a
slow UI loses old samples instead of growing memory) and posts rare messages to its screen. It holds
the app's rig lock for its whole life and turns every heater off in ``finally``, whatever happened; a
bundle hold it was given (``bench.hold_bundle``, the per-bundle run lock) is released after that, on every way
out (finish, abort, error, the app quitting), once the bundle's wires are stored.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import Any

from ..control.listener import RunListener
from ..core.faults import FaultRecord
from .messages import CycleDone, LoopEvent, ProcedureFinished

FEED_LEN = 4096


class ProcedureRunner(RunListener):
    """Runs ``fn(self)`` in a thread; as the run's listener it hands steps, cycles and events to the screen."""

    def __init__(
        self, rig, rig_lock: threading.Lock, target, name: str, fn: Callable[[ProcedureRunner], Any], hold=None
    ) -> None:
        self.rig = rig
        self.hold = hold  # a bench.BundleHold released when the thread ends (None: nothing held)
        self.rig_lock = rig_lock
        self.target = target  # the screen that receives messages
        self.name = name
        self.fn = fn
        self.feed: deque = deque(maxlen=FEED_LEN)
        self.loop = None
        self._stop = threading.Event()
        self.stop_reason = "aborted by operator"
        self.done = threading.Event()
        self.result: Any = None
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"smatui-{name}", daemon=True)

    # --- called from the procedure thread -----------------------------------------------------------
    def on_loop(self, loop) -> None:
        self.loop = loop
        if self._stop.is_set():  # a stop that came before the loop existed
            loop.request_stop(self.stop_reason)

    def on_step(self, record) -> None:
        self.feed.append(record)

    def on_cycle(self, summary) -> None:
        self.target.post_message(CycleDone(summary))

    def on_event(self, t_s: float, kind: str, text: str, fault: FaultRecord | None = None) -> None:
        self.target.post_message(LoopEvent(t_s, kind, text, fault))

    def stop_requested(self) -> bool:
        return self._stop.is_set()

    def _run(self) -> None:
        try:
            with self.rig_lock:
                try:
                    self.result = self.fn(self)
                except BaseException as exc:  # reported to the screen; heaters go off below
                    self.error = exc
                finally:
                    try:
                        self.rig.all_off()
                    except Exception:  # all_off must never raise; never let it hide the outcome
                        pass
        finally:
            if self.hold is not None:
                self.hold.release()
        self.done.set()
        self.target.post_message(ProcedureFinished(self, self.result, self.error))

    # --- called from the UI thread ------------------------------------------------------------------
    def start(self) -> ProcedureRunner:
        try:
            self._thread.start()
        except BaseException:
            if self.hold is not None:
                self.hold.release()  # no thread: nothing would ever let the bundle go
            raise
        return self

    @property
    def running(self) -> bool:
        return self._thread.is_alive() and not self.done.is_set()

    def stop(self, reason: str = "aborted by operator") -> None:
        """Heaters off at the next control period (0.2 s at most on a real rig)."""
        self.stop_reason = reason
        self._stop.set()
        loop = self.loop
        if loop is not None:
            loop.request_stop(reason)

    def join(self, timeout_s: float | None = None) -> bool:
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def drain(self, limit: int | None = None) -> list:
        """Everything the thread has handed over since the last call (oldest first)."""
        out: list = []
        feed = self.feed
        while feed and (limit is None or len(out) < limit):
            out.append(feed.popleft())
        return out
