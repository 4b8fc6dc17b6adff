"""junit.xml from a campaign summary: one testcase per case, suites grouped by the first axis.

Why JUnit: every CI server reads it and shows failures with their messages. The shape is the
common one (Jenkins / Ant): `<testsuites>` of `<testsuite>` with `<properties>` (the group's
axis values), `<testcase classname name time>` with `<failure>`, `<error>` or `<skipped>`;
the reasons are the message and the text, the key metrics go to `<system-out>`.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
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


def junit_tree(summary: dict) -> ET.ElementTree:
    campaign = summary["campaign"]
    groups: dict[str, list[dict]] = {}
    for case in summary["cases"]:
        groups.setdefault(_group(summary, case), []).append(case)
    root = ET.Element("testsuites", name=campaign)
    totals = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0, "time": 0.0}
    first_axis = (summary.get("axes") or [{}])[0].get("name")
    for group, cases in groups.items():
        suite = ET.SubElement(root, "testsuite", name=f"{campaign}[{group}]")
        props = ET.SubElement(suite, "properties")
        ET.SubElement(props, "property", name="campaign", value=campaign)
        if first_axis and group != EXTRA_GROUP:
            ET.SubElement(props, "property", name=first_axis, value=group.split("=", 1)[1])
        counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0, "time": 0.0}
        for case in cases:
            _testcase(suite, campaign, group, case, counts)
        for k, v in counts.items():
            suite.set(k, f"{v:.3f}" if k == "time" else str(v))
            totals[k] += v
    for k, v in totals.items():
        root.set(k, f"{v:.3f}" if k == "time" else str(v))
    ET.indent(root)
    return ET.ElementTree(root)


def _testcase(suite: ET.Element, campaign: str, group: str, case: dict, counts: dict) -> None:
    wall = float((case.get("metrics") or {}).get("wall_s") or 0.0)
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
    out = ET.SubElement(tc, "system-out")
    out.text = (f"verdict: {verdict}\naxes: {axes}\nseed: {case.get('seed')}\n"
                f"metrics: {metrics}\nrun: {case.get('run_dir')}\n")


def write_junit(summary: dict, path: Path) -> Path:
    tmp = path.with_suffix(".xml.tmp")
    junit_tree(summary).write(tmp, encoding="utf-8", xml_declaration=True)
    tmp.replace(path)
    return path
