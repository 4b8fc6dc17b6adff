"""Campaign files: expansion, ids, seeds, criteria, paths, hashes, and every bad input."""

from __future__ import annotations

import socket
import subprocess
import tomllib

import pytest

from hil.errors import ConfigError
from testbench.campaign.spec import check_key, load_campaign
from testbench.scenario.schema import load_scenario

from .conftest import HILBENCH, SMALL


def test_matrix_extra_cases_repeats_and_criteria(write_campaign, tmp_path) -> None:
    path = write_campaign(SMALL.replace('name = "small"', 'name = "small"\nrepeats = 2') + """
[[cases]]
id = "outage"
base = "{scen}/faults/hovercraft_outage_failsafe.toml"
set = { duration = 2.0 }
criteria = { max_rmse_pos_m = 0.9 }
""")
    c = load_campaign(path)
    ids = [x.id for x in c.cases]
    assert ids[:2] == ["uncertainty=0_loss=0_r1", "uncertainty=0_loss=0_r2"]
    assert len(ids) == 10 and ids[-1] == "outage_r2"
    assert [a.name for a in c.axes] == ["uncertainty", "loss"]
    first, second = c.cases[0], c.cases[1]
    assert (first.seed, second.seed) == (1, 2)  # base seed + repeat - 1
    doc = tomllib.loads(c.cases[6].text)  # uncertainty=0.2, loss=0.2, r1
    assert doc["plant"]["parameters"]["uncertainty"] == 0.2
    assert doc["link"]["impair"]["to_plant"]["loss"] == 0.2
    assert doc["criteria"] == {"max_rmse_pos_m": 5.0, "max_deadline_miss_ratio": 1.0}
    assert c.cases[6].axes == {"uncertainty": "0.2", "loss": "0.2"}
    outage = tomllib.loads(c.cases[-1].text)
    assert outage["criteria"]["max_rmse_pos_m"] == 0.9  # the case's own over the campaign's
    assert outage["duration"] == 2.0 and outage["failsafe"]["action"] == "zero"
    # the case file stands on its own: absolute binding, loads from any folder
    (tmp_path / "elsewhere").mkdir()
    case_file = tmp_path / "elsewhere" / "s.toml"
    case_file.write_text(c.cases[6].text)
    assert load_scenario(case_file).plant.parameters["uncertainty"] == 0.2


def test_hash_is_stable_and_follows_the_content(write_campaign) -> None:
    a = load_campaign(write_campaign(SMALL))
    b = load_campaign(write_campaign(SMALL))
    assert [x.hash for x in a.cases] == [x.hash for x in b.cases]
    c = load_campaign(write_campaign(SMALL.replace("duration = 1.0", "duration = 1.5")))
    assert not {x.hash for x in a.cases} & {x.hash for x in c.cases}


def test_list_axis_with_labels_and_nested_short_form(write_campaign) -> None:
    cmd = '["{python}", "-m", "controllers.hovercraft_nmpc", "--reference", "{reference}"'
    c = load_campaign(write_campaign(f"""
base = "{{scen}}/hovercraft_case1.toml"
[matrix]
clock = ["lockstep"]
plant.parameters.wind_on = [0, 1]
[matrix.controller]
key = "controller.command"
values = [{cmd}], {cmd}, "--horizon", "20"]]
labels = ["np8", "np20"]
"""))
    assert [x.id for x in c.cases][:2] == ["clock=lockstep_wind_on=0_controller=np8",
                                           "clock=lockstep_wind_on=0_controller=np20"]
    assert tomllib.loads(c.cases[1].text)["controller"]["command"][-1] == "20"


def test_check_key_names_what_exists_nearby() -> None:
    base = {"link": {"impair": {"to_controller": {"loss": 0.1}}}, "plant": {}}
    assert check_key(base, "link.impair.to_controller.loss") == ""
    assert check_key(base, "link.impair.to_plant.delay_ms") == ""  # known, optional
    msg = check_key(base, "link.impair.to_controller.los")
    assert "under 'link.impair.to_controller'" in msg and "closest: loss" in msg
    assert "index into the array" in check_key(base, "events.0.value")


def _problems(path) -> list[str]:
    with pytest.raises(ConfigError) as exc:
        load_campaign(path)
    return [str(p) for p in exc.value.problems]


def test_unknown_axis_key(write_campaign) -> None:
    path = write_campaign(SMALL.replace('"plant.parameters.uncertainty"', '"plant.paramters.x"'))
    (msg,) = _problems(path)
    assert str(path) in msg and "matrix.plant.paramters.x.key = 'plant.paramters.x'" in msg
    assert "closest: parameters" in msg


def test_misspelt_plant_parameter_is_reported_once(write_campaign) -> None:
    path = write_campaign(SMALL.replace('"plant.parameters.uncertainty"',
                                        '"plant.parameters.uncertanty"'))
    (msg,) = _problems(path)
    assert "plant.parameters.uncertanty" in msg and "closest: uncertainty" in msg
    assert "(cases uncertanty=0_loss=0, uncertanty=0_loss=0.2, " in msg


def test_empty_matrix_and_no_cases(write_campaign) -> None:
    (msg,) = _problems(write_campaign(SMALL.replace("[0.0, 0.2]\n[matrix.loss]", "[]\n"
                                                    "[matrix.loss]")))
    assert "matrix.plant.parameters.uncertainty.values = []" in msg and "empty matrix" in msg
    (msg,) = _problems(write_campaign('base = "{scen}/hovercraft_case1.toml"\n'))
    assert "matrix = missing: expected at least one axis" in msg


def test_duplicate_ids(write_campaign) -> None:
    text = SMALL + '[[cases]]\nid = "x"\n[[cases]]\nid = "x"\nset = { duration = 2.0 }\n'
    (msg,) = _problems(write_campaign(text))
    assert "cases = 'x': expected distinct case ids" in msg


def test_all_problems_of_all_cases_at_once(write_campaign) -> None:
    text = "bogus = 1\n" + SMALL.replace("values = [0.0, 0.2]", "values = [0.0, 1.5]")
    text = text.replace('"plant.parameters.uncertainty" = [0.0, 0.2]',
                        '"plant.parameters.uncertainty" = [0.0, 0.2]\nclock = ["fast"]')
    msgs = _problems(write_campaign(text))
    assert any("bogus = 1: expected one of the campaign keys" in m for m in msgs)
    assert any("clock = 'fast'" in m for m in msgs)  # every case
    assert any("link.impair.to_controller.loss = 1.5" in m and "loss=1.5" in m for m in msgs)


def test_cli_bad_input_exits_2_and_writes_nothing(write_campaign, tmp_path) -> None:
    path = write_campaign(SMALL.replace('"plant.parameters.uncertainty"', '"plant.nope"'))
    out = tmp_path / "out"
    p = subprocess.run([HILBENCH, "campaign", str(path), "--out", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert "plant.nope" in p.stderr and not out.exists()


def test_unreachable_cluster_exits_2_and_writes_nothing(write_campaign, tmp_path) -> None:
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "out"
    p = subprocess.run([HILBENCH, "campaign", str(write_campaign(SMALL)), "--out", str(out),
                        "--cluster", f"tcp://127.0.0.1:{port}"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert f"--cluster tcp://127.0.0.1:{port}: no Dask scheduler answered within" in p.stderr
    assert not out.exists()
