"""Telemetry status codes: the hovercraft's two values and the ROV's rov.dbc value table."""

import cantools

from controllers.common import status
from fmus.build import plant_dir


def test_hovercraft_codes() -> None:
    assert status.hovercraft_code("success") == 0
    assert status.hovercraft_code("Solved_To_Acceptable_Level") == 0
    assert status.hovercraft_code("Maximum_Iterations_Exceeded") == 1


def test_rov_codes() -> None:
    assert status.rov_code({}) == status.OK
    assert status.rov_code({"status": "Solve_Succeeded"}) == status.OK
    assert status.rov_code({"status": "Maximum_Iterations_Exceeded"}) == status.MAX_ITER
    assert status.rov_code({"status": "Infeasible_Problem_Detected"}) == status.INFEASIBLE
    assert status.rov_code({"status": "Invalid_Number_Detected"}) == status.SOLVER_ERROR
    assert status.rov_code({"status": "success", "fallback": True}) == status.FALLBACK


def test_rov_codes_match_the_dbc_value_table() -> None:
    db = cantools.database.load_file(str(plant_dir("rov") / "rov.dbc"))
    choices = db.get_message_by_name("CTRL_TELEMETRY").get_signal_by_name("Status").choices
    named = {int(k): str(v) for k, v in choices.items()}
    ours = {getattr(status, n): n for n in ("OK", "MAX_ITER", "INFEASIBLE", "SOLVER_ERROR",
                                            "FALLBACK")}
    assert named == ours
