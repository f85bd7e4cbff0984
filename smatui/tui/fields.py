"""Reading form fields: refuse what is not what was asked for, never edit the typed text into something else."""

from __future__ import annotations

from ..core.errors import SmatuiError


class FieldError(SmatuiError, ValueError):
    """A form field holds something else than asked for; the message says what to type."""


def whole_number(text: str, what: str) -> int:
    """'25' -> 25; '2.5', '2e1', '' -> FieldError (the Input's integer type would silently drop the '.')."""
    s = text.strip()
    if not s or not (s.isdigit() or (s[0] in "+-" and s[1:].isdigit())):
        raise FieldError(f"{what} must be a whole number, e.g. 100 (got '{text}')")
    return int(s)


def number(text: str, what: str, example: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise FieldError(f"{what} must be a number, e.g. {example} (got '{text}')") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise FieldError(f"{what} must be a finite number, e.g. {example}")
    return value
