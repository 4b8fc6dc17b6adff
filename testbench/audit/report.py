"""The audit's report as text (a terminal table) and as strict JSON (NaN becomes null)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

PCT_KEYS = ("p50", "p95", "p99", "max")


def json_safe(value: Any) -> Any:
    """NaN/inf -> None and numpy scalars -> Python, so the document is strict JSON."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def to_json(report: dict[str, Any]) -> str:
    return json.dumps(json_safe(report), indent=2, allow_nan=False) + "\n"


def write_json(report: dict[str, Any], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(to_json(report))


def _f(v: Any, digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if abs(v) < 1e-9:
            return "0"
        return f"{v:.{digits}g}" if abs(v) < 1e5 else f"{v:.0f}"
    return str(v)


def _p(block: dict[str, Any] | None) -> str:
    block = block or {}
    return "/".join(_f(block.get(k)) for k in PCT_KEYS)


def _refused(by_reason: dict[str, int]) -> str:
    """Frames by reason: refused by the receiving bus (foreign sender, impersonated,
    malformed) or ignored by the receiving node (a stale set-point)."""
    return ", ".join(f"{n} {reason}" for reason, n in by_reason.items()) or "0"


def _table(title: str, header: tuple[str, ...], rows: list[tuple[str, ...]]) -> list[str]:
    if not rows:
        return []
    cols = [header, *rows]
    widths = [max(len(r[i]) for r in cols) for i in range(len(header))]
    line = "  ".join(f"{{:<{w}}}" for w in widths)
    return [f"{title}", "  " + line.format(*header), *("  " + line.format(*r) for r in rows), ""]


def format_table(r: dict[str, Any]) -> str:
    """A readable summary: damage notes first (they qualify every number after them)."""
    out: list[str] = []
    log = r["log"]
    state = "closed" if log["closed"] else ("TRUNCATED" if log["truncated"] else "not closed")
    out.append(f"audit of {log['path']} ({log['file_size']} bytes, {log['messages']} messages, "
               f"{state})")
    run = r.get("run") or {}
    if run:
        out.append("run: " + ", ".join(f"{k}={run[k]}" for k in ("scenario", "clock", "seed",
                                                                 "controller_period") if k in run))
    for note in log["skipped"]:
        out.append(f"  skipped: {note}")
    out.append("")
    out += _table("channels (inter-arrival / jitter in ms, p50/p95/p99/max; sim time)",
                  ("channel", "count", "rate Hz", "inter-arrival", "jitter", "wall jitter"),
                  [_chan_row(k, v) for k, v in r["channels"].items()]
                  + [_chan_row(f"  {topic} {mt}", v) for topic, lk in r["link"].items()
                     for mt, v in lk["msg_types"].items()])
    out += _table("link quality (from delivered bytes: sequence counters and CRC)",
                  ("direction", "received", "corrupted", "lost", "dup", "reordered",
                   "loss ratio", "not delivered", "refused", "ignored"),
                  [(k, _f(v["received"]), _f(v["corrupted"]), _f(v["lost"]),
                    _f(v["duplicated"]), _f(v["reordered"]), _f(v["loss_ratio"]),
                    _f(v["records_without_delivery"]), _refused(v.get("refused", {})),
                    _refused(v.get("ignored", {})))
                   for k, v in r["link"].items()])
    lat, dl, co, rt = r["latency"], r["deadline"], r["controller"], r["realtime"]
    rows = [("latency sim ms", _p(lat["sim_ms"]) + f"  ({lat['commands']} commands)"),
            ("latency wall ms", _p(lat["wall_ms"])),
            *[(f"sample age ms {lk['direction']}", _p(lk["sample_age_ms"])
               + f"  (mean {_f(lk['sample_age_ms']['mean'])}, std "
                 f"{_f(lk['sample_age_ms']['std'])})")
              for lk in r["link"].values() if lk.get("sample_age_ms")],
            *[(f"line use {lk['direction']}", f"{_f(lk['wire']['utilisation'])} of "
               f"{lk['wire']['baud']} baud ({_f(lk['wire']['bytes'])} bytes, 10 bits each)")
              for lk in r["link"].values() if lk.get("wire")],
            ("solve ms", _p(co["solve_ms"]) + f"  (status != 0: {co['status_nonzero']})"),
            ("deadline misses", f"{dl['misses']} of {dl['samples']} samples "
                                f"(ratio {_f(dl['ratio'])}; late {dl['late']}, never "
                                f"{dl['never']}, pending at end {dl['pending_at_end']})"),
            ("overruns", f"{rt['overruns']} of {rt['steps']} steps (ratio "
                         f"{_f(rt['overrun_ratio'])})"),
            ("lateness ms", _p(rt["lateness_ms"])),
            ("real-time factor", _rtf(rt["rtf"])),
            ("failsafe", f"{r['failsafe']['activations']} activations, "
                         f"{_f(r['failsafe']['total_s'])} s")]
    if co.get("rx_frames") is not None or co.get("rx_errors") is not None:
        rows.append(("controller rx", f"frames {_f(co.get('rx_frames'))}, errors "
                                      f"{_f(co.get('rx_errors'))}"))
    if r["events"]:
        rows.append(("events", ", ".join(f"{k} {n}" for k, n in r["events"].items())))
    width = max(len(k) for k, _ in rows)
    out += ["timing (p50/p95/p99/max)"] + [f"  {k:<{width}}  {v}" for k, v in rows]
    for m in dl["first"][:5]:
        out.append(f"    miss: sample {m['sample_t']:.3f} s {m['kind']}"
                   + (f" ({m['latency_ms']:.1f} ms)" if m["latency_ms"] is not None else ""))
    return "\n".join(out)


def _chan_row(name: str, v: dict[str, Any]) -> tuple[str, ...]:
    return (name, _f(v["count"]), _f(v["rate_hz"]), _p(v["sim"]["interarrival_ms"]),
            _p(v["sim"]["jitter_ms"]), _p(v["wall"]["jitter_ms"]))


def _rtf(rtf: dict[str, Any]) -> str:
    parts = [f"overall {_f(rtf.get('overall'))}"]
    for k, v in rtf.items():
        if k != "overall" and isinstance(v, dict) and v.get("windows"):
            parts.append(f"{k} windows min {_f(v['min'])} max {_f(v['max'])}")
    return "; ".join(parts)
