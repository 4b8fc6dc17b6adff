"""What the hovercraft NMPC's preparation leaves for the next sample (`Prepared`).

Preparation and feedback (Diehl's real-time iteration split, as acados does it): with the
default HPIPM RTI (one iteration, no terminal set, no jit), ``prepare()``, called in the
idle time after an answer went out, does the next sample's work that needs no measurement
for the predicted next sample (t + h, shift 1, no input override): the reference rows and
the gradient for the plan's heading branch, the shifted guess, and the linearisation of
every stage after the first. ``make_step`` then finds it and does only node 0's part, the
QP and the answer; any miss (another time, shift, override, heading branch, a reset) falls
back to the full path for what it touches. The numbers are those of the full path bit for
bit (`tests/controllers/test_rti_prepare.py`). ``solve_ms`` / ``solve_cpu_ms`` time what
runs at arrival for the solve (first stage's linearisation + QP after a preparation); the
preparation's own time is ``prepare_ms`` / ``prepare_cpu_ms`` (attributes, never sent).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi


@dataclass
class Prepared:
    """What `HovercraftNMPC.prepare` left for the sample at `t`: the plan it shifted (`old`,
    the guess valid while it is still the plan), the reference rows with their unshifted
    heading column and the heading branch taken, the rows after the first and g for it."""

    old: np.ndarray
    t: float
    rows: np.ndarray
    col: np.ndarray
    branch: float
    yref: np.ndarray
    g: np.ndarray
    w_guess: np.ndarray

    def reference(self, psi: float, gmap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`_yref(t, psi)` and its g: the prepared ones when psi is on the predicted
        heading branch, else the rows' heading put back and shifted as `_yref` does."""
        rows, col = self.rows, self.col
        branch = TWO_PI * round((psi - col[0]) / TWO_PI)
        if branch == self.branch:
            return self.yref, self.g
        rows[:, 2] = col
        rows[:, 2] += branch
        yref = rows[1:]
        return yref, gmap @ yref.ravel()
