"""The one problem collector of the testbench's user files (scenarios, faults, impairments,
thruster nodes, campaigns).

Readers take typed values out of nested TOML tables and, instead of raising, collect a
`hil.errors.Problem` per thing wrong: the file, the dotted key, the value found and what was
expected, so a user fixes a file in one pass. This module imports nothing of the testbench, so
every schema module can use it.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Collection, Iterable
from typing import Any, TypeGuard

from hil.errors import Problem


def is_number(value: object) -> TypeGuard[int | float]:
    """A finite int or float, not a bool."""
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))


def _anything(value: float) -> bool:
    return True


def _did_you_mean(value: str, options: Iterable[str]) -> str:
    hint = difflib.get_close_matches(value, list(options), n=1)
    return f" (did you mean '{hint[0]}'?)" if hint else ""


class Problems:
    """Collects the problems of one file; `problems` may be a list shared with a caller."""

    def __init__(self, file: str, problems: list[Problem] | None = None) -> None:
        self.file = file
        self.problems: list[Problem] = [] if problems is None else problems

    def bad(self, key: str, value: object, expected: str) -> None:
        self.problems.append(Problem(self.file, key, value, expected))

    def unknown(self, table: dict[str, Any], allowed: Collection[str], path: str = "", *,
                what: str = "keys", suffix: str = "", suggest: bool = False) -> bool:
        """A problem per key of `table` not in `allowed` (at `path.key`, or `key` at the top
        level); `suggest` adds the closest allowed key. True when there were none."""
        extras = sorted(set(table) - set(allowed))
        for extra in extras:
            hint = _did_you_mean(extra, allowed) if suggest else ""
            self.bad(f"{path}.{extra}" if path else extra, table[extra],
                     f"one of the {what} {sorted(allowed)}{suffix}{hint}")
        return not extras

    def one_of(self, key: str, value: object, options: tuple[str, ...], *,
               suggest: bool = False) -> str | None:
        """`value` if it is one of `options`, else a problem and None."""
        if isinstance(value, str) and value in options:
            return value
        hint = _did_you_mean(str(value), options) if suggest else ""
        self.bad(key, value, f"one of {list(options)}{hint}")
        return None

    def table(self, doc: dict[str, Any], key: str, allowed: Collection[str] | None = None,
              required: bool = True) -> dict[str, Any]:
        """The table at the last part of the dotted `key`; {} (and a problem, if required or
        not a table) otherwise. `allowed`: the keys it may have (None: any)."""
        value = doc.get(key.rsplit(".", 1)[-1])
        if value is None:
            if required:
                self.bad(key, None, "a table")
            return {}
        if not isinstance(value, dict):
            self.bad(key, value, "a table")
            return {}
        if allowed is not None:
            self.unknown(value, allowed, key)
        return value

    def number(self, doc: dict[str, Any], key: str, default: float | None = None, *,
               lo: float = -math.inf, hi: float = math.inf, positive: bool = False) -> float:
        """A finite number in [lo, hi] (> 0 if `positive`) at the last part of `key`; missing
        without a default, or wrong: a problem and the default (0.0 / 1.0 without one)."""
        value = doc.get(key.rsplit(".", 1)[-1], default)
        if value is None:
            self.bad(key, None, "a number")
            return 0.0
        if not (is_number(value) and lo <= value <= hi and (value > 0 or not positive)):
            rng = (f"a number in [{lo}, {hi}]" if not positive else "a positive number"
                   + (f" up to {hi:g}" if hi < math.inf else ""))
            self.bad(key, value, rng)
            return default if default is not None else 1.0
        return float(value)

    def in_range(self, table: dict[str, Any], name: str, path: str,
                 default: float | None = None, lo: float = -math.inf,
                 hi: float = math.inf) -> float:
        """`table[name]`, a finite number in [lo, hi]; missing without a default, or wrong: a
        problem at `path.name` and the default (0.0 without one)."""
        value = table.get(name, default)
        if not (is_number(value) and lo <= value <= hi):
            self.bad(f"{path}.{name}", value, f"a number in [{lo:g}, {hi:g}]")
            return default if default is not None else 0.0
        return float(value)

    def checked(self, entry: dict[str, Any], path: str, name: str, expected: str,
                ok: Callable[[float], bool] = _anything, default: float | None = None,
                required: bool = False) -> float | None:
        """`entry[name]`, a finite number that passes `ok`; wrong or missing when required: a
        problem at `path.name` and None; missing otherwise: the default."""
        if name not in entry:
            if required:
                self.bad(f"{path}.{name}", None, expected)
            return None if required else default
        value = entry[name]
        if not is_number(value) or not ok(value):
            self.bad(f"{path}.{name}", value, expected)
            return None
        return float(value)

    def choice(self, doc: dict[str, Any], key: str, options: tuple[str, ...],
               default: str) -> str:
        """One of `options` at the last part of `key`; wrong: a problem and the default."""
        found = self.one_of(key, doc.get(key.rsplit(".", 1)[-1], default), options)
        return default if found is None else found

    def string(self, doc: dict[str, Any], key: str, default: str | None = None) -> str:
        """A non-empty string at the last part of `key`; wrong: a problem and the default."""
        value = doc.get(key.rsplit(".", 1)[-1], default)
        if not isinstance(value, str) or not value:
            self.bad(key, value, "a non-empty string")
            return default or ""
        return value
