"""Reading form fields: refuse what is not what was asked for, never edit the typed text into something else.

A number field of a screen is one parameter of ``core.limits`` (the table the command line reads too):
``initial`` is its default as typed, ``hint`` says what it is and its range, ``read`` reads it back (digits 0-9
only, a strict whole number where the table wants one, then the table's range).
"""

from __future__ import annotations

from ..core.errors import SmatuiError
from ..core.limits import LIMITS, LimitError, check


class FieldError(SmatuiError, ValueError):
    """A form field holds something else than asked for; the message says what to type."""


def _ascii(text: str, s: str, what: str, example: str) -> None:
    if not s.isascii():  # '²'.isdigit() and float('٣') == 3.0: only the digits 0-9 are read as a number
        raise FieldError(f"{what} must be written with the digits 0-9, e.g. {example} (got '{text}')")


def whole_number(text: str, what: str, example: str = "100") -> int:
    """'25' -> 25; '2.5', '2e1', '' -> FieldError (the Input's integer type would silently drop the '.')."""
    s = text.strip()
    _ascii(text, s, what, example)
    if not s or not (s.isdigit() or (s[0] in "+-" and s[1:].isdigit())):
        raise FieldError(f"{what} must be a whole number, e.g. {example} (got '{text}')")
    return int(s)


def number(text: str, what: str, example: str) -> float:
    _ascii(text, text.strip(), what, example)
    try:
        value = float(text)
    except ValueError:
        raise FieldError(f"{what} must be a number, e.g. {example} (got '{text}')") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise FieldError(f"{what} must be a finite number, e.g. {example}")
    return value


def initial(name: str) -> str:
    """The parameter's default as a field shows it ('140', '0.15'); '' when the table has none."""
    return LIMITS[name].default_text()


def hint(name: str) -> str:
    """What the parameter is and its range, e.g. 'random seed (0 to 4294967295)'."""
    p = LIMITS[name]
    return f"{p.help} ({p.describe()})" if p.help else p.describe()


def read(name: str, text: str, what: str) -> int | float:
    """The typed value of the named parameter, or FieldError saying what to type."""
    p = LIMITS[name]
    example = p.default_text() or p.format_value(p.high)
    value = whole_number(text, what, example) if p.integer else number(text, what, example)
    try:
        return check(name, value, what)
    except LimitError as exc:
        raise FieldError(str(exc)) from None
