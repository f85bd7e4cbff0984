"""A small TOML writer for smatui's own files (the stdlib reads TOML with ``tomllib`` but cannot write it).

It writes what smatui's plan files hold: top-level keys with strings, booleans, integers, finite floats and
lists of those, and arrays of tables (``[[name]]``) of the same. Anything else raises ValueError, so a file
it writes always reads back with ``tomllib`` to the same values (tests/store/test_toml_write.py).
"""

from __future__ import annotations

import json
import math
import re

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    if not isinstance(k, str) or not k:
        raise ValueError(f"TOML keys must be non-empty strings, not {k!r}")
    return k if _BARE_KEY.match(k) else json.dumps(k)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write the non-finite number {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a JSON string is a valid TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise ValueError(f"cannot write {type(v).__name__} {v!r} to TOML")


def dumps(doc: dict) -> str:
    """TOML text for ``doc``: scalars and lists at the top, then each list of dicts as an array of tables."""
    lines, tables = [], []
    for k, v in doc.items():
        if v is None:
            continue  # TOML has no null: a missing key reads as absent
        if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.append((k, v))
        elif isinstance(v, dict):
            raise ValueError(f"nested table {k!r}: only arrays of tables are supported")
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, rows in tables:
        for row in rows:
            lines.append("")
            lines.append(f"[[{_key(k)}]]")
            for rk, rv in row.items():
                if rv is not None:
                    lines.append(f"{_key(rk)} = {_value(rv)}")
    return "\n".join(lines) + "\n"
