"""One holder at a time: a lock file beside the data it guards, refused at once when another process holds it.

The bundle run lock (``BundleRegistry.bundle_in_use``) and the campaign run lock (``campaign_in_use``) are
both this. Not thread-local: the TUI takes a lock in its UI thread and its procedure thread lets it go (a
thread-local lock released from another thread would stay held until garbage-collected). The operating
system drops the lock with the process, so a crash never leaves it held.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

from filelock import FileLock, Timeout

from .session import SessionError, check_plain_name

LOCK_MODE = 0o644  # as the registry's files


@contextmanager
def exclusive(lock_path: Path, busy: str):
    """Hold ``lock_path`` for the ``with`` body; SessionError(``busy``) at once when someone else holds it."""
    try:
        lock_path.parent.mkdir(parents=True, exist_ok=True)
        lock = FileLock(lock_path, timeout=0, mode=LOCK_MODE, thread_local=False)
        lock.acquire()
    except Timeout:
        raise SessionError(busy) from None
    except OSError as exc:
        raise SessionError(f"cannot use the sessions folder {lock_path.parent}: {exc.strerror or exc}") from None
    try:
        yield
    finally:
        lock.release()


def campaign_in_use(sessions_dir, name: str):
    """Hold campaign ``name`` for one ``campaign run``: a second run of it would run the same trial twice."""
    check_plain_name(name, "campaign name")
    folder = Path(sessions_dir)
    return exclusive(
        folder / f".{name}.campaign.lock",
        f"campaign {name} is being run by another program in {folder}: wait for it to stop, or stop it first",
    )
