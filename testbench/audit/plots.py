"""PNG plots of an audit: histograms and time series with fault windows shaded.

Uses matplotlib's object API with the Agg canvas (no pyplot, no global backend switch), so
it works headless and inside other programs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from testbench.audit.core import Audit

PLOTS = ("latency_hist.png", "jitter_hist.png", "timeseries.png", "link_loss.png",
         "control_events.png")


def _fig(rows: int = 1, height: float = 3.2) -> tuple[Figure, Any]:
    fig = Figure(figsize=(9, height * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, squeeze=False)[:, 0]
    return fig, axes


def _shade(ax: Any, series: dict[str, Any]) -> None:
    labelled: set[str] = set()
    for w in series.get("fault_windows", []):
        lab = w["label"] if w["label"] not in labelled else None
        labelled.add(w["label"])
        if w["end"] > w["start"]:
            ax.axvspan(w["start"], w["end"], color="tab:red", alpha=0.15, label=lab)
        else:
            ax.axvline(w["start"], color="tab:red", alpha=0.5, label=lab)
    for i, (a, b) in enumerate(series.get("failsafe_windows", [])):
        ax.axvspan(a, b, color="tab:orange", alpha=0.2, label="failsafe" if i == 0 else None)


def _hist(ax: Any, data: np.ndarray, label: str) -> None:
    data = data[np.isfinite(data)]
    if data.size:
        ax.hist(data, bins=60, alpha=0.6, label=f"{label} (n={data.size})")


def _empty(ax: Any, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in this log", ha="center", va="center",
            transform=ax.transAxes)


def write_plots(audit: Audit, out_dir: Path) -> list[Path]:
    """Write the five PNGs into ``out_dir``; returns their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    s = audit.series
    log = (audit.report.get("log") or {}).get("path")
    paths = []
    for name, fn in zip(PLOTS, (_latency_hist, _jitter_hist, _timeseries, _link_loss,
                                lambda _: control_events(log)), strict=True):
        fig = fn(s)
        path = out_dir / name
        fig.savefig(path, dpi=100)
        paths.append(path)
    return paths


def _latency_hist(s: dict[str, Any]) -> Figure:
    fig, (ax,) = _fig()
    _hist(ax, s["latency_sim_ms"], "sim")
    _hist(ax, s["latency_wall_ms"], "wall")
    if not s["latency_sim_ms"].size:
        _empty(ax, "commands")
    ax.set(title="latency: sample -> applied command", xlabel="ms", ylabel="commands")
    ax.legend(loc="upper right", fontsize=8) if s["latency_sim_ms"].size else None
    return fig


def _jitter_hist(s: dict[str, Any]) -> Figure:
    fig, (ax,) = _fig()
    for name, (_, j) in s["jitter"].items():
        _hist(ax, j, name)
    if not s["jitter"]:
        _empty(ax, "arrivals")
    else:
        ax.legend(loc="upper right", fontsize=8)
    ax.set(title="inter-arrival jitter |dt - median| (sim time)", xlabel="ms", ylabel="count")
    return fig


def _timeseries(s: dict[str, Any]) -> Figure:
    fig, (a1, a2, a3) = _fig(3, 2.6)
    if s["latency_t"].size:
        a1.plot(s["latency_t"], s["latency_sim_ms"], ".", ms=2, label="sim")
        a1.plot(s["latency_t"], s["latency_wall_ms"], ".", ms=2, label="wall")
        a1.legend(loc="upper right", fontsize=8)
    a1.set(ylabel="latency ms", title="latency, jitter and real-time factor")
    for name, (t, j) in s["jitter"].items():
        a2.plot(t, j, ".", ms=2, label=name)
    if s["jitter"]:
        a2.legend(loc="upper right", fontsize=8)
    a2.set(ylabel="jitter ms")
    for win, (t, v) in s["rtf"].items():
        if t.size:
            a3.plot(t, v, "-o" if t.size < 50 else "-", ms=3, label=f"{win:g} s windows")
    if any(t.size for t, _ in s["rtf"].values()):
        a3.legend(loc="upper right", fontsize=8)
    a3.set(ylabel="real-time factor", xlabel="simulation time, s")
    a3.ticklabel_format(axis="y", useOffset=False)
    for ax in (a1, a2, a3):
        _shade(ax, s)
    return fig


def _link_loss(s: dict[str, Any]) -> Figure:
    topics = list(s["link"]) or ["(no link)"]
    fig, axes = _fig(len(topics), 2.6)
    for ax, topic in zip(axes, topics, strict=True):
        kinds = s["link"].get(topic, {})
        for kind in ("lost", "corrupted", "duplicated", "reordered"):
            if kind in kinds:
                t, n = kinds[kind]
                ax.step(t, np.cumsum(n), where="post", label=kind)
        if kinds:
            ax.legend(loc="upper left", fontsize=8)
        else:
            _empty(ax, "link problems")
        _shade(ax, s)
        ax.set(title=f"{topic}: detected from seq and CRC", ylabel="cumulative frames")
    axes[-1].set_xlabel("simulation time, s")
    return fig


def control_events(log: str | Path | None) -> Figure:
    """Horizon against t and the time between events against t (the hovercraft paper's
    Figs. 9-10), from the controller's event telemetry (testbench.results.metrics)."""
    from testbench.results.metrics import event_series

    fig, (a1, a2) = _fig(2, 2.6)
    ev = event_series(Path(log)) if log else {}
    if ev and ev["horizon"].size:
        a1.step(ev["horizon_t"], ev["horizon"], where="post")
    else:
        _empty(a1, "horizon telemetry")
    a1.set(title="prediction horizon and time between solves", ylabel="horizon Np")
    if ev and ev["inter_event_s"].size:
        a2.plot(ev["event_t"], ev["inter_event_s"], ".", ms=3)
        a2.set_ylim(bottom=0.0)
    else:
        _empty(a2, "events")
    a2.set(ylabel="inter-event time, s", xlabel="simulation time, s")
    return fig
