"""The package's one base error, and the errors that more than one layer raises."""

from __future__ import annotations


class SmatuiError(Exception):
    """Base of every error smatui raises on purpose: the front ends turn these into one line."""


class CalibrationError(SmatuiError, ValueError):
    """A calibration (thermal model fit or camera intrinsics) that cannot be made or used."""


class InputError(SmatuiError, ValueError):
    """Input a command cannot work with (a missing file, a session name already taken): nothing was written."""
