"""The hovercraft NMPC's settings (`NmpcSettings`), checked when made: their own module so
the controller's (`nmpc.py`) stays about the problem and its solve."""

from __future__ import annotations

from dataclasses import dataclass

from controllers.common.solver_settings import solver_problems
from controllers.hovercraft.model import NU

NY = 3  # tracked outputs (x, y, psi)
_SOLVERS = ("rti", "ipopt")
_QP_SOLVERS = ("hpipm", "kkt", "qrqp", "osqp", "qpoases")


@dataclass(frozen=True)
class NmpcSettings:
    """Controller settings, frozen once the controller is built.

    Defaults are the paper's (Sec. 4.2): h = 0.1 s, Np = 8, Q = diag(10, 10, 2), P = diag(1, 1, 1)
    and R = diag(1, 1) on (tau_u, tau_r) (the paper's diag(1, 1, 1) with tau_v = 0). The rate
    penalty uses the same R, as in the paper's |du|_R^2 term. The paper asks for rate limits
    but gives no numbers: 0.5 N and 0.5 N.m per 0.1 s step (a third of the thrust range in
    0.3 s), plausible for small air propellers and rudders. ``u_max = None`` takes the limits
    from the parameter file (tau_u_max, tau_r_max). ``jit`` compiles the RTI linearisation
    with the system C compiler (about 3 s at construction, ~50 us less per step); if that
    fails the interpreted Function is kept, so it is opt-in and never fatal.
    ``qp_solver="kkt"`` is the compiled KKT active-set step with HPIPM as its fallback
    (``jit`` does not apply: that step's linearisation is already in its generated C).
    """

    h: float = 0.1
    Np: int = 8
    Q: tuple[float, float, float] = (10.0, 10.0, 2.0)
    P: tuple[float, float, float] = (1.0, 1.0, 1.0)
    R: tuple[float, float] = (1.0, 1.0)
    R_du: tuple[float, float] = (1.0, 1.0)
    du_max: tuple[float, float] = (0.5, 0.5)
    u_max: tuple[float, float] | None = None
    substeps: int = 2
    solver: str = "rti"
    qp_solver: str = "hpipm"
    rti_iters: int = 1
    jit: bool = False
    ipopt_max_iter: int = 200
    ipopt_tol: float = 1e-8
    # Options the paper's text implies (Eqs. 10-11, L56-58, Remark 1 L77); the defaults keep
    # today's controller, so the shipped scenarios' logs stay identical.
    du_from_1: bool = False  # True: no |du_0|_Rdu^2 term (Eq. 10 sums du from i = 1)
    terminal_eps: float | None = None  # hard terminal set ||y_N - y_ref,N||_P <= eps

    def __post_init__(self) -> None:
        problems = []
        if not (isinstance(self.Np, int) and self.Np >= 1):
            problems.append(f"Np must be an integer >= 1, got {self.Np!r}")
        if not self.h > 0.0:
            problems.append(f"h must be > 0, got {self.h!r}")
        for name, n in (("Q", NY), ("P", NY), ("R", NU), ("R_du", NU)):
            val = getattr(self, name)
            if len(val) != n:
                problems.append(f"{name} must have {n} entries, got {len(val)}")
            elif any(not (w >= 0.0) for w in val):
                problems.append(f"{name} weights must be >= 0, got {tuple(val)}")
        for name in ("du_max", "u_max"):
            val = getattr(self, name)
            if val is None:
                continue
            if len(val) != NU or any(not (v > 0.0) for v in val):
                problems.append(f"{name} must be {NU} positive limits, got {val!r}")
        if self.terminal_eps is not None and not self.terminal_eps > 0.0:
            problems.append(f"terminal_eps must be > 0, got {self.terminal_eps!r}")
        problems += solver_problems(self, _SOLVERS, _QP_SOLVERS)
        if problems:
            raise ValueError("invalid NmpcSettings: " + "; ".join(problems))
