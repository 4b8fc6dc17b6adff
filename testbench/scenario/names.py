"""Names that become folder names (scenario names, campaign names, case ids): sanitised to
one safe path component, so a run folder `runs/<name>` can never leave `runs/`."""

from __future__ import annotations

import re

SAFE = re.compile(r"[^A-Za-z0-9._=+-]+")
MAX_NAME = 120


def sanitise(text: str, default: str = "case") -> str:
    """A safe file name on every system: runs of other characters become '-', leading and
    trailing '-' and '.' go (no '..', no hidden file), at most 120 characters."""
    out = SAFE.sub("-", text).strip("-.")
    return out[:MAX_NAME].rstrip("-.") or default
