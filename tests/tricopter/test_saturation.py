"""Why a motor at 60 % loses the wind hover (README, the tricopter fault campaign): the
mixer does not saturate. It does not know the motor is weak, so the lost roll torque is the
rate loop's to make up, and at the paper's roll-rate I gain that takes seconds, during which
the attitude loop holds a large roll error. The FMU's saturation flag (`sat`) and rotor
headroom (`rotor_util`) say so, and they do flag a degraded rotor asked past its limit."""

from __future__ import annotations

import math
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from controllers.tricopter.model import side_force_ratio
from testbench.cli import main as cli_main
from testbench.log.reader import read_log

ROOT = Path(__file__).parents[2]
OUT = ["phi", "sat", "rotor_util", "om1", "om2", "mu"]


def fly(make_tri, p: dict, thrust_n: float, steps: int, fault_step: int | None = None,
        **params: float) -> np.ndarray:
    """Hold the level hover attitude (roll trimmed for the tilt's side force) and a thrust;
    the right front motor drops to 60 % at `fault_step`. Rows: OUT after each 10 ms step."""
    plant = make_tri(2)
    plant.initialize(noise_on=0.0, **params)
    rows = []
    for k in range(steps):
        if k == fault_step:
            plant.set(motor_eff_1=0.6)
        plant.set(phi_sp=-math.atan(side_force_ratio(p)), theta_sp=0.0, psi_sp=0.0,
                  thrust_sp=thrust_n / p["thrust_max"])
        plant.step(0.01)
        rows.append(plant.get(OUT))
    return np.array(rows)


def hover_thrust(p: dict) -> float:
    c = side_force_ratio(p)
    return (p["m_empty"] + p["payload"]) * p["g"] * math.sqrt(1.0 + c * c)


def test_nominal_hover_is_not_saturated(make_tri, tri_params: dict) -> None:
    r = fly(make_tri, tri_params, hover_thrust(tri_params), 200)
    assert np.all(r[:, 1] == 0.0)
    # the mixer asks for the hover speed, about 450 of 650 rad/s
    assert 0.6 < r[-1, 2] < 0.75


def test_flag_is_set_when_the_degraded_rotor_is_asked_past_its_limit(make_tri,
                                                                    tri_params: dict) -> None:
    """32 N: healthy rotors have headroom; with rotor 1 at 60 % the rate loop asks rotor 1
    for the thrust it lacks, past omega_max, and the mixer clips it."""
    healthy = fly(make_tri, tri_params, 32.0, 60)
    weak = fly(make_tri, tri_params, 32.0, 60, fault_step=0)
    assert np.all(healthy[:, 1] == 0.0) and healthy[:, 2].max() < 0.95
    assert weak[-1, 1] == 1.0 and weak[-1, 2] > 1.0
    assert weak[-1, 3] == pytest.approx(tri_params["omega_max"], abs=1e-3)  # rotor 1 clipped
    assert weak[-1, 4] < 0.9 * tri_params["omega_max"]  # rotor 2 is not


def test_a_weak_motor_in_hover_costs_roll_not_rotor_speed(make_tri, tri_params: dict) -> None:
    """The explanation itself: after the fault no rotor and no tilt is clipped and the
    largest speed asked stays under 85 % of the limit, yet the roll is 15+ deg off its
    set-point and still 10 deg off a second later, the time the paper's roll-rate I
    (0.05) takes; at PX4's default I (0.2) it is within 5 deg by then."""
    p = tri_params
    r = fly(make_tri, p, hover_thrust(p), 200, fault_step=100)
    err = np.degrees(np.abs(r[:, 0] + math.atan(side_force_ratio(p))))
    assert np.all(r[:, 1] == 0.0) and r[:, 2].max() < 0.85
    assert np.abs(r[100:, 5]).max() < 0.7 * p["mu_max"]  # the tilt has travel left
    assert err[100:150].max() > 15.0 and err[-1] > 10.0
    fast = fly(make_tri, p, hover_thrust(p), 200, fault_step=100, rate_i_roll=0.2)
    assert np.degrees(abs(fast[-1, 0] + math.atan(side_force_ratio(p)))) < 5.0


def test_fault_binding_is_the_shipped_one_plus_the_mixer() -> None:
    """The campaign's binding repeats binding.toml's signals unchanged (the controller gets
    what it gets in the shipped scenarios) and adds the saturation signals."""
    def read(name: str) -> dict:
        return tomllib.loads((ROOT / "fmus/tricopter" / name).read_text())
    base, faults = read("binding.toml"), read("binding_faults.toml")
    for group, signals in base["signals"].items():
        for name, spec in signals.items():
            assert faults["signals"][group][name] == spec, (group, name)
    assert {k: v for k, v in faults.items() if k != "signals"} == {
        k: v for k, v in base.items() if k != "signals"}
    added = set(faults["signals"]["state"]) - set(base["signals"]["state"])
    assert {"sat", "rotor_util"} <= added
    assert set(faults["signals"]) == set(base["signals"])
    campaign = tomllib.loads((ROOT / "campaigns/tricopter_faults.toml").read_text())
    assert campaign["set"]["plant.binding"].endswith("fmus/tricopter/binding_faults.toml")


def test_wind_hover_with_a_weak_motor_drifts_unsaturated(tmp_path: Path, capsys) -> None:
    """Closed loop, NMPC over MAVLink: the right front motor at 60 % from 1 s. The roll
    command goes to the NMPC's 20 deg bound, the vehicle cannot follow it and drifts east
    with the fan's jet, and the mixer's flag stays clear: no actuator ran out."""
    out = tmp_path / "run"
    code = cli_main([
        "run", str(ROOT / "scenarios/tricopter/wind_hover_nmpc.toml"), "--out", str(out),
        "--duration", "3", "--quiet",
        "--set", 'plant.binding="' + str(ROOT / "fmus/tricopter/binding_faults.toml") + '"',
        "--set", "criteria.max_rmse_pos_m=100.0",
        "--set", 'events=[{ t = 1.0, signal = "parameters.motor_eff_1", action = "set", '
                 'value = 0.6 }]'])
    capsys.readouterr()
    assert code == 0
    sys.path.insert(0, str(ROOT / "campaigns"))
    try:
        from tricopter_faults import authority  # the table script's own reading
    finally:
        sys.path.remove(str(ROOT / "campaigns"))
    a = authority(out, None, fault_s=1.0)
    last = [m.data["signals"] for m in read_log(out / "log.mcap", topics=["/plant/state"])][-1]
    assert a["sat_logged"] and a["sat_frac"] == 0.0 and a["first_sat_s"] is None
    assert a["rotor_util_max"] < 1.0
    assert a["roll_on_bound_frac"] > 0.5 and a["roll_err_max_deg"] > 15.0
    assert last["y"] > 1.5  # 2 s on: east, with the fan's jet and the tilt's side force
