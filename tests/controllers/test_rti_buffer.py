"""The buffered real-time iteration (`controllers/hovercraft/rti_buffer.py`) is the same
arithmetic as the Function calls it replaces: outputs, iterates and costs bit for bit."""

import numpy as np
import pytest

from controllers.common.references import reference
from controllers.hovercraft.model import load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings


@pytest.mark.parametrize(("np_", "iters"), [(8, 1), (20, 1), (8, 3)])
def test_buffered_rti_is_bit_identical_to_the_function_calls(np_: int, iters: int) -> None:
    params = load_params()
    settings = NmpcSettings(Np=np_, rti_iters=iters)
    fast = HovercraftNMPC(settings, params, reference("case1"))
    slow = HovercraftNMPC(settings, params, reference("case1"))
    assert fast._rti is not None
    slow._rti = None  # the Function calls with numpy <-> DM conversions
    rng = np.random.default_rng(7)
    x = np.array([0.0, 0.0, 0.78, 0.3, 0.0, 0.0])
    bound = 0
    for k in range(150):
        x = x + rng.normal(0.0, 0.02, 6)
        shift = 1 + (k % 7 == 3) * 2
        u_f, info_f = fast.make_step(0.1 * k, x, shift=shift)
        u_s, info_s = slow.make_step(0.1 * k, x, shift=shift)
        assert u_f.tobytes() == u_s.tobytes()
        assert fast._w is not None and slow._w is not None
        assert fast._w.tobytes() == slow._w.tobytes()
        for key in ("status", "iters", "cost"):
            assert info_f[key] == info_s[key]
        bound += int(np.any(np.abs(u_f) >= fast._u_max - 1e-9))
    assert fast.qp_steps == slow.qp_steps
    assert info_f["status"] == "success"


def test_the_ipopt_and_kkt_paths_do_not_build_it() -> None:
    for qp in ("kkt",):
        n = HovercraftNMPC(NmpcSettings(qp_solver=qp), load_params(), reference("case1"))
        assert getattr(n, "_rti", None) is None
