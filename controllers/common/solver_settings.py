"""Checks the NMPC settings dataclasses share: integrator substeps and solver options."""

from __future__ import annotations


def solver_problems(s, solvers: tuple[str, ...], qp_solvers: tuple[str, ...]) -> list[str]:
    """Problems with `s.substeps`, `s.solver`, `s.qp_solver`, `s.rti_iters`,
    `s.ipopt_max_iter` and `s.ipopt_tol`, each naming the field and the value."""
    problems = []
    for name in ("substeps", "rti_iters", "ipopt_max_iter"):
        value = getattr(s, name)
        if not (isinstance(value, int) and value >= 1):
            problems.append(f"{name} must be an integer >= 1, got {value!r}")
    if s.solver not in solvers:
        problems.append(f"solver must be one of {solvers}, got {s.solver!r}")
    if s.qp_solver not in qp_solvers:
        problems.append(f"qp_solver must be one of {qp_solvers}, got {s.qp_solver!r}")
    if not s.ipopt_tol > 0.0:
        problems.append(f"ipopt_tol must be > 0, got {s.ipopt_tol!r}")
    return problems
