"""The KKT step's tolerance and sign checks made in its generated C (``checked``,
controllers/common/rti.py): the same active-set steps and the same answers to the last bit
as the checks in numpy, for the field robot's NMPC steering back onto the path at its yaw
rate limit (the input bounds held and released, samples of several steps)."""

from __future__ import annotations

import numpy as np

from controllers.common.rti import ShootingOCP
from controllers.field_robot.control import DT, FieldNMPC, N
from controllers.field_robot.model import shooting_map
from controllers.field_robot.path import NearestPointReference, field_path


def test_checked_kkt_steps_match_numpys_checks() -> None:
    a = FieldNMPC(NearestPointReference(field_path()))
    b = FieldNMPC(NearestPointReference(field_path()))
    b.ocp = ShootingOCP(shooting_map(DT, 2, noise=False), N, 3, a.ocp.hdiag, checked=False)
    for m in (a, b):
        m.ocp.wait_compiled()
    assert a.ocp._checked and not b.ocp._checked
    rng = np.random.default_rng(3)
    x = np.array([0.0, 1.5, -0.6])  # 1.5 m off the path, heading away: r saturates
    p = np.array([1.0, 1.0, 1.0])
    for _ in range(80):
        xhat = x + rng.normal(0.0, [0.02, 0.02, 0.01])
        ra, ia = a.make_step(xhat, p)
        rb, ib = b.make_step(xhat, p)
        assert ra == rb and ia["status"] == ib["status"]
        np.testing.assert_array_equal(a._w, b._w)
        x = x + DT * np.array([np.cos(x[2]), np.sin(x[2]), ra])
    assert a.ocp.kkt_solves == b.ocp.kkt_solves
    assert a.ocp.kkt_solves > 80 + 5  # samples of several steps were met
    assert a.ocp.steps == b.ocp.steps
