"""PNG plots of the campaign report, returned as bytes (the report embeds them as data URIs).

Uses matplotlib's object API on the Agg canvas (no pyplot, no global backend), so it runs
headless, in worker processes and inside other programs. Per case: trajectory, tracking
error, inputs and timing from the run's own MCAP log (and the timing audit). Across the
matrix: a metric against an axis, one line per combination of the other axes.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from testbench.log import schemas as ls
from testbench.log.reader import read_log

MAX_LINES = 8
DPI = 80


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def _fig(rows: int, cols: int, w: float, h: float) -> tuple[Figure, Any]:
    fig = Figure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False)


def _reference(run_dir: Path):
    """The case's reference trajectory object, or None (plots then show no reference)."""
    try:
        from testbench.running.run import load_reference
        from testbench.scenario.schema import load_scenario

        return load_reference(load_scenario(run_dir / "scenario.toml"))
    except Exception:  # a report must not fail on one case's missing pieces
        return None


def _shade(ax: Any, series: dict[str, Any]) -> None:
    for w in series.get("fault_windows", []):
        if w["end"] > w["start"]:
            ax.axvspan(w["start"], w["end"], color="tab:red", alpha=0.12)
        else:
            ax.axvline(w["start"], color="tab:red", alpha=0.5)
    for a, b in series.get("failsafe_windows", []):
        ax.axvspan(a, b, color="tab:orange", alpha=0.2)


def case_figure(run_dir: Path, clock: str) -> bytes | None:
    """Trajectory, error, inputs and timing of one case; None when there is no log."""
    log = run_dir / "log.mcap"
    if not log.exists():
        return None
    t, state, ti, inputs = [], [], [], []
    for m in read_log(log, (ls.TOPIC_PLANT_STATE, ls.TOPIC_PLANT_INPUTS)):
        if m.topic == ls.TOPIC_PLANT_STATE:
            t.append(m.data["t"])
            state.append(m.data["signals"])
        else:
            ti.append(m.data["t"])
            inputs.append(m.data["signals"])
    fig, ax = _fig(2, 2, 11, 7)
    (traj, err), (inp, tim) = ax
    ta = np.asarray(t, dtype=float)
    x = np.array([s.get("x", math.nan) for s in state])
    y = np.array([s.get("y", math.nan) for s in state])
    psi = np.array([s.get("psi", math.nan) for s in state])
    ref = _reference(run_dir)
    r = ref.at(ta) if ref is not None and ta.size else None
    traj.plot(y, x, label="plant", lw=1.2)
    if r is not None:
        traj.plot(r[:, 1], r[:, 0], "--", label="reference", lw=1.0)
        err.plot(ta, x - r[:, 0], label="e_x (m)", lw=1)
        err.plot(ta, y - r[:, 1], label="e_y (m)", lw=1)
        err.plot(ta, np.angle(np.exp(1j * (psi - r[:, 2]))), label="e_psi (rad)", lw=1)
    traj.set(title="trajectory (NED: north up)", xlabel="y east (m)", ylabel="x north (m)")
    traj.set_aspect("equal", adjustable="datalim")
    err.set(title="tracking error", xlabel="t (s)")
    for name in (inputs[0] if inputs else {}):
        inp.step(ti, [d.get(name, math.nan) for d in inputs], where="post", label=name, lw=1)
    inp.set(title="plant inputs (applied commands)", xlabel="t (s)")
    _timing(tim, log, clock)
    for a in (traj, err, inp, tim):
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7, loc="best")
        a.grid(alpha=0.3)
    return _png(fig)


def _timing(ax: Any, log: Path, clock: str) -> None:
    from testbench.audit.core import audit_log

    try:
        s = audit_log(log).series
    except Exception:  # a damaged log: the other three plots still say something
        ax.text(0.5, 0.5, "no timing (log unreadable)", ha="center", transform=ax.transAxes)
        return
    _shade(ax, s)
    lt = s["latency_t"]
    base = "wall" if clock == "realtime" else "sim"
    key = "latency_wall_ms" if clock == "realtime" else "latency_sim_ms"
    if lt.size:
        ax.plot(lt, s[key], ".", ms=2, label=f"latency ({base}) ms")
        if clock != "realtime":
            ax.plot(lt, s["latency_wall_ms"], ".", ms=2, alpha=0.5, label="answer (wall) ms")
    if s["solve_t"].size:
        ax.plot(s["solve_t"], s["solve_ms"], lw=0.8, label="solve ms")
    ax.set(title="timing (faults red, failsafe orange)", xlabel="t (s)", ylabel="ms")


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v) if math.isfinite(v) else None


def metric_vs_axis(cases: list[dict], axis: dict, others: list[dict],
                   metrics: list[tuple[str, str]]) -> bytes:
    """Each metric against one axis; a line per combination of the other axes (mean over
    repeats), or the mean with a min-max band when there are too many combinations."""
    name = axis["name"]
    numeric = all(_num(v) is not None for v in axis["values"])
    order = {lab: i for i, lab in enumerate(axis["labels"])}
    fig, ax = _fig(1, len(metrics), 4.2 * len(metrics), 3.2)
    groups: dict[str, list[dict]] = {}
    for c in cases:
        if c["axes"].get(name) not in order:
            continue
        other = ", ".join(f"{o['name']}={c['axes'].get(o['name'])}" for o in others)
        groups.setdefault(other or "all", []).append(c)
    for a, (key, label) in zip(ax[0], metrics, strict=True):
        lines = _lines(groups, name, key, order, axis, numeric)
        if len(lines) > MAX_LINES:
            xs = sorted({x for xs_, _ in lines.values() for x in xs_})
            stack = [[ys[list(xs_).index(x)] for xs_, ys in lines.values() if x in xs_]
                     for x in xs]
            a.plot(xs, [np.mean(v) for v in stack], "o-", label=f"mean of {len(lines)}")
            a.fill_between(xs, [min(v) for v in stack], [max(v) for v in stack], alpha=0.2,
                           label="min-max")
        else:
            for other, (xs, ys) in lines.items():
                a.plot(xs, ys, "o-", label=other, lw=1.2, ms=4)
        if not numeric:
            a.set_xticks(range(len(axis["labels"])), axis["labels"], rotation=20, fontsize=7)
        a.set(title=f"{label} vs {name}", xlabel=name, ylabel=label)
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0] and len(lines) > 1:
            a.legend(fontsize=6, loc="best")
    return _png(fig)


def _position(v: Any, i: int, numeric: bool) -> float:
    """Where a case sits on the x axis: its value on a numeric axis (every value is then a
    number), else the value's index."""
    x = _num(v)
    return x if numeric and x is not None else float(i)


def _lines(groups: dict[str, list[dict]], name: str, key: str, order: dict[str, int],
           axis: dict, numeric: bool) -> dict[str, tuple[list[float], list[float]]]:
    out = {}
    for other, cs in groups.items():
        by: dict[float, list[float]] = {}
        for c in cs:
            v = _num((c.get("metrics") or {}).get(key))
            if v is None:
                continue
            i = order[c["axes"][name]]
            x = _position(axis["values"][i], i, numeric)
            by.setdefault(x, []).append(v)
        if by:
            xs = sorted(by)
            out[other] = (xs, [float(np.mean(by[x])) for x in xs])
    return out


def events_figure(run_dir: Path) -> bytes | None:
    """Horizon and inter-event time against t (the hovercraft paper's Figs. 9-10); None
    when the case's controller reported neither (most controllers)."""
    from testbench.results.metrics import event_series

    log = run_dir / "log.mcap"
    if not log.exists():
        return None
    ev = event_series(log)
    if not ev["horizon"].size:
        return None
    fig, ax = _fig(2, 1, 11, 4.5)
    ax[0][0].step(ev["horizon_t"], ev["horizon"], where="post")
    ax[0][0].set(ylabel="horizon Np", title="prediction horizon and time between solves")
    if ev["inter_event_s"].size:
        ax[1][0].plot(ev["event_t"], ev["inter_event_s"], ".", ms=3)
        ax[1][0].set_ylim(bottom=0.0)
    ax[1][0].set(ylabel="inter-event time, s", xlabel="simulation time, s")
    return _png(fig)
