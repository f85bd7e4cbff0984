"""Open a rig backend by name: the one place the CLI and the TUI turn ``--rig`` into a Rig."""

from __future__ import annotations

from .base import Rig, RigError

RIG_KINDS = ("sim", "emulated", "serial")


def open_rig(kind: str, *, clock=None, seed: int = 0, port: str | None = None, n_channels: int = 4, **options) -> Rig:
    """Return a connected rig. ``clock`` is the control loop's clock (the simulated plant follows it)."""
    if kind == "sim":
        from .sim import SimulatedRig

        return SimulatedRig(clock=clock, seed=seed, n_channels=n_channels, **options)
    if kind == "serial":
        from .serial_rig import SerialRig

        options.pop("bundle_key", None)
        options.pop("lift", None)
        return SerialRig.open(port=port, **options)
    if kind == "emulated":
        from .emulated import open_emulated_rig

        options.pop("bundle_key", None)  # the emulated plant is the paper's linear model for every bundle
        options.pop("lift", None)
        return open_emulated_rig(seed=seed, **options)
    raise RigError(f"unknown rig '{kind}': use one of {', '.join(RIG_KINDS)}")
