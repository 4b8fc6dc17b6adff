"""Telemetry status codes the controller processes send with every sample.

The solvers report a free-form status string (CasADi's qpsol ``success`` flag, IPOPT's
``return_status``); the links carry a small integer instead, so the bench can count bad
solves (``status_nonzero``) without knowing the solvers:

* hovercraft (MAVLink NAMED_VALUE_FLOAT ``status``): OK, or NOT_SOLVED for anything else;
* ROV (CAN CTRL_TELEMETRY ``Status``, the value table of ``fmus/rov/rov.dbc``): OK,
  MAX_ITER, INFEASIBLE, SOLVER_ERROR, FALLBACK.
"""

from __future__ import annotations

from collections.abc import Mapping

__all__ = [
    "FALLBACK", "INFEASIBLE", "MAX_ITER", "NOT_SOLVED", "OK", "SOLVED", "SOLVER_ERROR",
    "hovercraft_code", "rov_code",
]

# Solver status strings that count as a solved problem (qpsol, IPOPT).
SOLVED = frozenset({"success", "Solve_Succeeded", "Solved_To_Acceptable_Level"})

OK = 0  # both vehicles
NOT_SOLVED = 1  # hovercraft: the solver returned anything but SOLVED
MAX_ITER = 1  # ROV: iteration limit reached
INFEASIBLE = 2  # ROV: the solver declared the problem infeasible
SOLVER_ERROR = 3  # ROV: any other failure
FALLBACK = 4  # ROV: the controller applied its fallback command instead of the solution


def hovercraft_code(status: str) -> int:
    """The hovercraft's telemetry code for a solver status string."""
    return OK if status in SOLVED else NOT_SOLVED


def rov_code(info: Mapping[str, object]) -> int:
    """The ROV's CTRL_TELEMETRY Status code for a controller's step info (rov.dbc values)."""
    status = str(info.get("status", "success"))
    if info.get("fallback"):
        return FALLBACK
    if status in SOLVED:
        return OK
    if "Maximum" in status or "max_iter" in status.lower():
        return MAX_ITER
    if "nfeasible" in status:
        return INFEASIBLE
    return SOLVER_ERROR
