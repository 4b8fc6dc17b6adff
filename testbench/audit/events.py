"""What the run's events and its scenario say: event counts, failsafe activations, and the
fault windows the plots shade.

Why apart from the pass: these read only the ``/events`` records (collected during the pass)
and the scenario attached to the log, once, at the end.
"""

from __future__ import annotations

from typing import Any


def event_counts(events: list[dict[str, Any]]) -> dict[str, int]:
    """How many events of each kind the run logged (sorted by kind)."""
    out: dict[str, int] = {}
    for e in events:
        out[e["kind"]] = out.get(e["kind"], 0) + 1
    return dict(sorted(out.items()))


def failsafe(events: list[dict[str, Any]], last_t: float) -> dict[str, Any]:
    """Failsafe activations: each ``failsafe_on`` lasts until the next ``failsafe_off``, or
    to the end of the log (marked open)."""
    acts: list[dict[str, Any]] = []
    on: float | None = None
    for e in events:
        if e["kind"] == "failsafe_on" and on is None:
            on = float(e["t"])
        elif e["kind"] == "failsafe_off" and on is not None:
            acts.append({"t": on, "duration_s": float(e["t"]) - on, "open": False})
            on = None
    if on is not None:
        acts.append({"t": on, "duration_s": max(0.0, last_t - on), "open": True})
    return {"activations": len(acts), "total_s": sum(a["duration_s"] for a in acts),
            "list": acts}


_PAIRS = {"fault_start": ("fault_end", "fault"), "controller_pause": ("controller_resume",
                                                                      "controller pause")}


def fault_windows(scenario: dict[str, Any], events: list[dict[str, Any]],
                  last_t: float) -> list[dict[str, Any]]:
    """Windows to shade: the scenario's outages, events and controller faults, and the
    fault/pause events the run logged (a start without end lasts to the end of the log)."""
    out = _scenario_windows(scenario, last_t) + _logged_windows(events, last_t)
    return sorted(out, key=lambda w: w["start"])


def _scenario_windows(scenario: dict[str, Any], last_t: float) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    impair = ((scenario.get("link") or {}).get("impair") or {})
    for direction, cfg in sorted(impair.items()) if isinstance(impair, dict) else ():
        for w in (cfg or {}).get("outages", []) if isinstance(cfg, dict) else ():
            if isinstance(w, list) and len(w) == 2:
                out.append(_win(f"outage {direction}", w[0], w[1], "scenario"))
    for key, label in (("events", "event"), ("controller_faults", "controller fault")):
        for ev in scenario.get(key) or []:
            if isinstance(ev, dict) and isinstance(ev.get("t"), (int, float)):
                name = ev.get("kind") or ev.get("action") or label
                dur = ev.get("duration")
                end = ev["t"] + dur if isinstance(dur, (int, float)) else last_t
                out.append(_win(f"{label}: {name}", ev["t"], end, "scenario"))
    return out


def _logged_windows(events: list[dict[str, Any]], last_t: float) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    open_: dict[tuple[str, str], float] = {}
    for e in events:
        kind = e["kind"]
        name = str(e["details"].get("name") or e["details"].get("fault") or "")
        for start, (end, label) in _PAIRS.items():
            if kind == start:
                open_[(label, name)] = float(e["t"])
            elif kind == end and (label, name) in open_:
                out.append(_win(f"{label} {name}".strip(), open_.pop((label, name)), e["t"],
                                "events"))
        if kind == "controller_kill":
            out.append(_win("controller kill", e["t"], last_t, "events"))
    for (label, name), t0 in open_.items():
        out.append(_win(f"{label} {name}".strip(), t0, last_t, "events"))
    return out


def _win(label: str, start: float, end: float, source: str) -> dict[str, Any]:
    return {"label": label, "start": float(start), "end": float(end), "source": source}
