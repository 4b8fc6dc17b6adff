"""A campaign's `[matrix]`: its axes (short form `"key" = [values]`, or long form tables with
key/keys, values, labels and name), checked against the base scenario, and their cartesian
product in file order as case drafts (`testbench.campaign.spec` reads the file, adds the
explicit cases and validates every case)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import tomli_w

from testbench.scenario.names import SAFE as _SAFE
from testbench.scenario.names import sanitise

__all__ = ["Axis", "matrix_axes", "matrix_drafts", "sanitise", "value_label"]


class _Reader(Protocol):
    """What the matrix needs of the campaign's reader: the shared collector, and whether a
    key exists in the base scenario."""

    def bad(self, key: str, value: object, expected: str) -> None: ...
    def table(self, doc: dict[str, Any], key: str, allowed: Any = None,
              required: bool = True) -> dict[str, Any]: ...
    def check(self, base: tuple[Path, dict], where: str, key: str, value: Any) -> bool: ...

AXIS_KEYS = {"key", "keys", "values", "labels", "name"}


@dataclass(frozen=True)
class Axis:
    name: str
    keys: tuple[str, ...]
    values: tuple[Any, ...]
    labels: tuple[str, ...]

    def label_of(self, value: Any) -> str | None:
        for v, lab in zip(self.values, self.labels, strict=True):
            if v == value:
                return lab
        return None if value is None else value_label(value)


def value_label(value: Any) -> str:
    """A short, readable label of an axis value for case ids and tables."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, int | str):
        return str(value)
    return _SAFE.sub("-", tomli_w.dumps({"v": value})[4:].strip())[:40]


def matrix_axes(r: _Reader, doc: dict, base: tuple[Path, dict] | None
                ) -> tuple[list[Axis], bool]:
    """The matrix's axes in file order, and whether any axis was declared at all."""
    entries = _entries(r.table(doc, "matrix", required=False))
    axes: list[Axis] = []
    for path, entry in entries:
        axis = _axis(r, path, entry, base, axes)
        if axis is not None:
            axes.append(axis)
    return axes, bool(entries)


def matrix_drafts(base: tuple[Path, dict], axes: list[Axis], common: dict[str, Any],
                  criteria: dict) -> list[tuple[str, Path, dict, dict[str, Any], bool]]:
    """One draft (id, base path, set values, criteria, explicit=False) per combination."""
    drafts: list[tuple[str, Path, dict, dict[str, Any], bool]] = []
    for combo in itertools.product(*(range(len(a.values)) for a in axes)):
        values = {}
        for a, i in zip(axes, combo, strict=True):
            for k in a.keys:
                values[k] = a.values[i]
        cid = "_".join(f"{a.name}={a.labels[i]}" for a, i in zip(axes, combo, strict=True))
        drafts.append((cid, base[0], {**common, **values}, criteria, False))
    return drafts


def _entries(table: dict, prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted path, entry) of every axis: nested tables without `values` are walked."""
    entries: list[tuple[str, Any]] = []
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and "values" not in v:
            entries += _entries(v, key)
        else:
            entries.append((key, v))
    return entries


def _axis(r: _Reader, path: str, entry: Any, base: tuple[Path, dict] | None,
          axes: list[Axis]) -> Axis | None:
    """One matrix entry as an axis (None if it cannot be one); `axes`: those before it."""
    where = f"matrix.{path}"
    if isinstance(entry, list):
        entry = {"key": path, "values": entry}
    if not isinstance(entry, dict):
        r.bad(where, entry, "a list of values, or a table with key/keys, values, labels")
        return None
    keys = _axis_keys(r, where, path, entry)
    if keys is None:
        return None
    values = _axis_values(r, where, entry)
    if values is None:
        return None
    labels = _axis_labels(r, where, entry, values)
    name = entry.get("name", path.rsplit(".", 1)[-1])
    name = sanitise(str(name))
    if any(a.name == name for a in axes):
        r.bad(where, name, "an axis name not used by another axis (give it a name)")
    if base is not None:
        key_where = f"{where}.key" if "keys" not in entry else f"{where}.keys"
        ok = all([r.check(base, key_where, k, None) for k in keys])
        if not ok:
            return None
    return Axis(name, tuple(keys), tuple(values), tuple(labels))


def _axis_keys(r: _Reader, where: str, path: str, entry: dict) -> list[str] | None:
    """The scenario keys an axis sets (default: its path); None if they are not usable."""
    for extra in sorted(set(entry) - AXIS_KEYS):
        r.bad(f"{where}.{extra}", entry[extra], f"one of the axis keys {sorted(AXIS_KEYS)}")
    keys = entry.get("keys", [entry.get("key", path)])
    if "key" in entry and "keys" in entry:
        r.bad(where, entry, "either key or keys, not both")
    if not isinstance(keys, list) or not keys or not all(isinstance(k, str) for k in keys):
        r.bad(f"{where}.keys", keys, "a non-empty list of dotted scenario keys")
        return None
    return keys


def _axis_values(r: _Reader, where: str, entry: dict) -> list | None:
    """An axis's values: a non-empty list (finite numbers); None if empty or not a list."""
    values = entry.get("values")
    if not isinstance(values, list) or not values:
        r.bad(f"{where}.values", values, "a non-empty list of values (an empty axis "
              "makes an empty matrix)")
        return None
    if any(isinstance(v, float) and not math.isfinite(v) for v in values):
        r.bad(f"{where}.values", values, "finite numbers")
    return values


def _axis_labels(r: _Reader, where: str, entry: dict, values: list) -> list[str]:
    """One safe, distinct label per value (default: the value, or its position)."""
    default = [value_label(v) if isinstance(v, int | float | str | bool) else str(i + 1)
               for i, v in enumerate(values)]
    labels = entry.get("labels", default)
    if (not isinstance(labels, list) or len(labels) != len(values)
            or not all(isinstance(x, str) and x for x in labels)):
        r.bad(f"{where}.labels", labels, f"{len(values)} non-empty strings, one per value")
        labels = default
    labels = [sanitise(x) for x in labels]
    if len(set(labels)) != len(labels):
        r.bad(f"{where}.labels", labels, "distinct labels (they make the case ids)")
    return labels
