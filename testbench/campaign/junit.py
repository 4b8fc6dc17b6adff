"""junit.xml from a campaign summary: one testcase per case, suites grouped by the first axis.

Why JUnit: every CI server reads it and shows failures with their messages. The shape is the
one the Jenkins xunit plugin's `junit-10.xsd` accepts (tests/campaign/junit-10.xsd, the test
validates every file against it): `<testsuites name time tests failures errors>` (no
`skipped` there: the schema has none) of `<testsuite name tests failures errors skipped time
timestamp hostname>` with `<properties>` (the campaign, the group's axis value, and each
case's key metrics as `<case id>.<metric column>`: the schema allows no properties inside a
`<testcase>`), `<testcase classname name time>` with `<failure>`, `<error>` or `<skipped>`;
the reasons are the message and the text. A case's `<system-out>` has its verdict, axes, seed
and metrics, and the run folder as `[[ATTACHMENT|/absolute/path]]` on a line of its own (the
Jenkins junit-attachments plugin's convention; absolute, because the plugin resolves the path
on the machine that ran the campaign).
"""

from __future__ import annotations

import socket
import time
import xml.etree.ElementTree as ET
from datetime import datetime
from pathlib import Path

from testbench.results.criteria import METRICS
from testbench.results.verdict import NOT_RUN

EXTRA_GROUP = "cases"


def _group(summary: dict, case: dict) -> str:
    axes = summary.get("axes") or []
    if not axes:
        return EXTRA_GROUP
    name = axes[0]["name"]
    label = (case.get("axes") or {}).get(name)
    return f"{name}={label}" if label is not None else EXTRA_GROUP


def _fmt(value: object) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def _seconds(value: object) -> float:
    """A time for the schema's SUREFIRE_TIME: a number >= 0 (a missing wall time is 0)."""
    return max(0.0, float(value)) if isinstance(value, int | float) else 0.0


def started(summary: dict) -> str:
    """When the campaign started, ISO 8601 with the UTC offset: summary.json's `created` (its
    end) less its wall time; now, for a summary without `created`."""
    try:
        end = datetime.strptime(summary["created"], "%Y-%m-%dT%H:%M:%S%z").timestamp()
    except (KeyError, TypeError, ValueError):
        end = time.time()
    start = datetime.fromtimestamp(end - _seconds(summary.get("wall_s"))).astimezone()
    return start.isoformat(timespec="seconds")


def junit_tree(summary: dict, base: Path | None = None) -> ET.ElementTree:
    """The JUnit document; `base` is the campaign folder (run folders are relative to it)."""
    campaign = summary["campaign"]
    groups: dict[str, list[dict]] = {}
    for case in summary["cases"]:
        groups.setdefault(_group(summary, case), []).append(case)
    root = ET.Element("testsuites", name=campaign)
    totals = {"tests": 0, "failures": 0, "errors": 0, "time": 0.0}
    first_axis = (summary.get("axes") or [{}])[0].get("name")
    stamp = started(summary)
    host = str(summary.get("hostname") or socket.gethostname())
    for group, cases in groups.items():
        suite = ET.SubElement(root, "testsuite", name=f"{campaign}[{group}]")
        props = ET.SubElement(suite, "properties")
        ET.SubElement(props, "property", name="campaign", value=campaign)
        if first_axis and group != EXTRA_GROUP:
            ET.SubElement(props, "property", name=first_axis, value=group.split("=", 1)[1])
        counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0, "time": 0.0}
        for case in cases:
            _properties(props, case)
            _testcase(suite, campaign, group, case, counts, base)
        for k, v in counts.items():
            suite.set(k, f"{v:.3f}" if k == "time" else str(v))
            if k in totals:
                totals[k] += v
        suite.set("timestamp", stamp)
        suite.set("hostname", host)
    for k, v in totals.items():
        root.set(k, f"{v:.3f}" if k == "time" else str(v))
    ET.indent(root)
    return ET.ElementTree(root)


def _properties(props: ET.Element, case: dict) -> None:
    """The case's key metrics as suite properties `<case id>.<column>` (numbers only)."""
    m = case.get("metrics") or {}
    for x in METRICS:
        v = m.get(x.column)
        if isinstance(v, int | float) and not isinstance(v, bool):
            ET.SubElement(props, "property", name=f"{case['id']}.{x.column}", value=_fmt(v))


def _run_dir(case: dict, base: Path | None) -> str:
    run = Path(str(case.get("run_dir") or f"runs/{case['id']}"))
    return str((base / run).resolve() if base is not None and not run.is_absolute() else run)


def _testcase(suite: ET.Element, campaign: str, group: str, case: dict, counts: dict,
              base: Path | None) -> None:
    wall = _seconds((case.get("metrics") or {}).get("wall_s"))
    tc = ET.SubElement(suite, "testcase", classname=f"{campaign}.{group}", name=case["id"],
                       time=f"{wall:.3f}")
    counts["tests"] += 1
    counts["time"] += wall
    reasons = "\n".join(case.get("reasons") or [])
    first = (case.get("reasons") or [""])[0].splitlines()[0] if case.get("reasons") else ""
    verdict = case["verdict"]
    if verdict == "fail":
        counts["failures"] += 1
        el = ET.SubElement(tc, "failure", message=first, type="criteria")
        el.text = reasons
    elif verdict in ("error", "aborted"):
        counts["errors"] += 1
        el = ET.SubElement(tc, "error", message=first, type=verdict)
        el.text = reasons
    elif verdict == NOT_RUN:
        counts["skipped"] += 1
        ET.SubElement(tc, "skipped", message=first or "not run")
    axes = ", ".join(f"{k}={v}" for k, v in (case.get("axes") or {}).items())
    m = case.get("metrics") or {}
    metrics = ", ".join(f"{x.column}={_fmt(m[x.column])}" for x in METRICS
                        if m.get(x.column) is not None)
    run = _run_dir(case, base)
    out = ET.SubElement(tc, "system-out")
    out.text = (f"verdict: {verdict}\naxes: {axes}\nseed: {case.get('seed')}\n"
                f"metrics: {metrics}\nrun: {run}\n[[ATTACHMENT|{run}]]\n")


def write_junit(summary: dict, path: Path) -> Path:
    tmp = path.with_suffix(".xml.tmp")
    junit_tree(summary, base=path.parent).write(tmp, encoding="utf-8", xml_declaration=True)
    tmp.replace(path)
    return path
