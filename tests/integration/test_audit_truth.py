"""The audit, from the log alone, recovers the impairments injected into real runs.

Real runs: the plant FMU, a controller process over UDP, the impairment layer, the MCAP log.
The controller is a small one that answers every sample at once (the audit does not need a
good controller, and 3000 samples then take seconds). Tolerances come from the sample size:
four binomial standard errors for rates, four standard errors of the mean for delays; counts
that the audit can see exactly (seq gaps without corruption, duplicates, CRC failures) must
match the injector's records exactly.
"""

from __future__ import annotations

import math

import pytest

from testbench.audit.core import audit_log
from testbench.log.reader import read_log
from testbench.running.run import run_scenario
from testbench.scenario.schema import load_scenario

ECHO = '''
import sys
from hil.transports.mavlink.endpoint import ControllerEndpoint
args = dict(zip(sys.argv[1::2], sys.argv[2::2]))
ControllerEndpoint(args["--link"], args["--binding"]).serve(
    lambda t, s: ({"tau_u": 0.3, "tau_r": 0.1}, {"solve_ms": 0.01}))
'''
CMD = ('command = ["{python}", "-m", "controllers.hovercraft_nmpc", "--reference", '
       '"{reference}"]')
DOWN, UP = "/link/mav0/to_controller", "/link/mav0/to_plant"


def run(make_scenario, tmp_path, impair: str, clock: str = "lockstep", duration: float = 60.0):
    script = tmp_path / "echo.py"
    script.write_text(ECHO)
    path = make_scenario(**{CMD: f'command = ["{{python}}", "{script}"]',
                            "duration = 60.0": f"duration = {duration}",
                            "period = 0.1": "period = 0.02",
                            'clock = "lockstep"': f'clock = "{clock}"'})
    path.write_text(path.read_text().replace("[link]", impair + "\n[link]"))
    out = tmp_path / "run"
    run_scenario(load_scenario(path), out, say=lambda *_: None)
    truth = {}
    for m in read_log(out / "log.mcap"):
        if m.topic.startswith("/link/"):
            key = (m.topic, m.data["fate"])
            truth[key] = truth.get(key, 0) + 1
    return audit_log(out / "log.mcap").report, truth


def within(p_hat: float, p: float, n: int) -> bool:
    return abs(p_hat - p) < 4 * math.sqrt(p * (1 - p) / n)


def test_loss_jitter_and_duplication_recovered(make_scenario, tmp_path):
    report, truth = run(make_scenario, tmp_path, '''
[link.impair.to_controller]
delay_ms = 20.0
jitter = { dist = "normal", sigma_ms = 5.0 }
loss = 0.05
duplicate = 0.02
''')
    down = report["link"][DOWN]
    sent = truth[(DOWN, "delivered")] + truth[(DOWN, "dropped")]
    assert sent > 3000
    assert down["lost"] == truth[(DOWN, "dropped")]  # every gap in seq is one dropped frame
    assert down["duplicated"] == truth[(DOWN, "duplicated")]
    assert within(down["loss_ratio"], 0.05, sent)
    assert within(down["duplicated"] / sent, 0.02, sent)
    age = down["sample_age_ms"]
    assert abs(age["mean"] - 20.0) < 4 * 5.0 / math.sqrt(age["n"])
    assert abs(age["std"] - 5.0) < 0.5
    assert report["link"][UP]["lost"] == report["link"][UP]["corrupted"] == 0


def test_outage_recovered(make_scenario, tmp_path):
    report, truth = run(make_scenario, tmp_path, '''
[link.impair.to_controller]
outages = [[10.0, 10.5]]
''')
    down = report["link"][DOWN]
    # 25 samples (50 Hz) and the heartbeat at 10 s fall into the 0.5 s window
    assert down["lost"] == truth[(DOWN, "dropped")] == 26
    never = [m["sample_t"] for m in report["deadline"]["first"] if m["kind"] == "never"]
    assert never == pytest.approx([10.0 + 0.02 * i for i in range(20)])  # the first 20 listed
    assert report["deadline"]["never"] == 25 and report["deadline"]["late"] == 0


def test_corruption_recovered(make_scenario, tmp_path):
    report, truth = run(make_scenario, tmp_path, '''
[link.impair.to_plant]
corrupt = { p = 0.02, bits = 1 }
''', duration=30.0)
    up = report["link"][UP]
    assert up["corrupted"] == truth[(UP, "corrupted")] > 0
    sent = sum(n for (topic, _), n in truth.items() if topic == UP)
    assert within(up["corrupted"] / sent, 0.02, sent)
    assert up["dropped_est"] == 0


def test_realtime_os_jitter_on_an_unimpaired_link(make_scenario, tmp_path, capsys):
    """What the operating system adds on its own: delivery of an unimpaired sample, and the
    plant step's lateness against its absolute schedule (reported, loosely bounded)."""
    report, _ = run(make_scenario, tmp_path, "", clock="realtime", duration=5.0)
    age = report["link"][DOWN]["sample_age_ms"]
    late = report["realtime"]["lateness_ms"]
    with capsys.disabled():
        print(f"\nOS jitter, realtime, unimpaired link: sample age ms p50 {age['p50']:.3f} "
              f"p99 {age['p99']:.3f} max {age['max']:.3f}; step lateness ms p50 "
              f"{late['p50']:.3f} p99 {late['p99']:.3f} max {late['max']:.3f}")
    # 250 samples (5 s at 20 ms); an unimpaired sample arrives within the step that sent it:
    # half a period at the median (one step late would be 20 ms), and no backlog building up
    # over the run (five periods at the 99th percentile), each plus how late the run's own
    # plant steps ran (a loaded machine delays the plant and the controller alike)
    assert age["n"] >= 240 and 0 <= age["p50"] < 10.0 + late["p50"]
    assert age["p50"] <= age["p99"] < 100.0 + late["p99"]
    assert report["link"][DOWN]["lost"] == 0
