"""The impairment models: rates within a tolerance computed from the sample size, exact where
the model is exact (outages, FIFO order, bit counts), and the same fates for the same seed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.impair import BurstLoss, DelayLine, Impairment, ImpairmentSpec, Jitter, link_rng
from hil.link import Frame

N = 20000
FRAME = Frame(bytes(range(40)))


def run(spec: ImpairmentSpec, n: int = N, seed: int = 1, period: float = 0.01):
    imp = Impairment(spec, link_rng(seed, "mav0", "to_controller"))
    return [imp.offer(FRAME, k * period) for k in range(n)]


def tol(p: float, n: int) -> float:
    """Four binomial standard errors."""
    return 4 * math.sqrt(p * (1 - p) / n)


def test_bernoulli_loss_rate():
    out = run(ImpairmentSpec(loss=0.05))
    lost = sum(c[0].fate == "dropped" for c in out) / N
    assert abs(lost - 0.05) < tol(0.05, N)
    assert all(c[0].reason == "loss" for c in out if c[0].fate == "dropped")


def test_duplication_and_corruption_rates_and_bits():
    out = run(ImpairmentSpec(duplicate=0.02, corrupt=0.03, corrupt_bits=2))
    dups = sum(len(c) == 2 for c in out) / N
    corrupt = [c[0] for c in out if c[0].fate == "corrupted"]
    assert abs(dups - 0.02) < tol(0.02, N)
    assert abs(len(corrupt) / N - 0.03) < tol(0.03, N)
    for c in corrupt:
        flipped = sum(bin(a ^ b).count("1") for a, b in zip(c.frame.data, FRAME.data,
                                                             strict=True))
        assert flipped == 2 and c.reason == "bits=2"


def test_normal_jitter_mean_and_spread():
    out = run(ImpairmentSpec(delay=0.020, jitter=Jitter("normal", sigma=0.005), reorder=True))
    d = np.array([c[0].deliver_t - c[0].send_t for c in out])
    assert abs(d.mean() - 0.020) < 4 * 0.005 / math.sqrt(N)
    assert abs(d.std() - 0.005) < 0.0002


def test_uniform_lognormal_and_trace_jitter():
    u = run(ImpairmentSpec(jitter=Jitter("uniform", low=0.001, high=0.003), reorder=True))
    d = np.array([c[0].deliver_t - c[0].send_t for c in u])
    assert d.min() >= 0.001 and d.max() <= 0.003 and abs(d.mean() - 0.002) < 1e-4
    ln = run(ImpairmentSpec(jitter=Jitter("lognormal", mu=1.0, sigma=0.5), reorder=True))
    d = np.array([c[0].deliver_t - c[0].send_t for c in ln]) * 1e3  # ms
    assert abs(np.log(d).mean() - 1.0) < 0.02 and abs(np.log(d).std() - 0.5) < 0.02
    tr = run(ImpairmentSpec(jitter=Jitter("trace", trace=(0.001, 0.004, 0.002))), n=6)
    assert [round(c[0].deliver_t - c[0].send_t, 9) for c in tr] == [0.001, 0.004, 0.002] * 2


def test_fifo_unless_reorder():
    spec = dict(delay=0.020, jitter=Jitter("normal", sigma=0.010))
    fifo = [c[0].deliver_t for c in run(ImpairmentSpec(**spec))]
    assert fifo == sorted(fifo)
    free = [c[0].deliver_t for c in run(ImpairmentSpec(**spec, reorder=True))]
    assert free != sorted(free)  # with 10 ms jitter on 10 ms spacing frames do swap


def test_outage_drops_exactly_its_window():
    out = run(ImpairmentSpec(outages=((1.0, 1.5),)), n=300)
    dropped = [c[0].send_t for c in out if c[0].fate == "dropped"]
    assert dropped == pytest.approx([1.0 + 0.01 * i for i in range(50)])
    assert all(c[0].reason == "outage" for c in out if c[0].fate == "dropped")


def test_gilbert_elliott_burst_statistics():
    p_gb, p_bg = 0.02, 0.25
    out = run(ImpairmentSpec(burst=BurstLoss(p_gb, p_bg)), n=100_000)
    lost = np.array([c[0].fate == "dropped" for c in out])
    stationary = p_gb / (p_gb + p_bg)
    assert abs(lost.mean() - stationary) < 0.01
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, lost, 0])))[::2]  # lengths of loss bursts
    assert abs(runs.mean() - 1 / p_bg) < 0.3  # geometric burst length


def test_same_seed_same_fates_other_seed_differs():
    spec = ImpairmentSpec(loss=0.1, duplicate=0.05, jitter=Jitter("normal", sigma=0.002))
    fates = [[(c.fate, c.deliver_t) for c in cs] for cs in run(spec, n=500, seed=7)]
    assert fates == [[(c.fate, c.deliver_t) for c in cs] for cs in run(spec, n=500, seed=7)]
    assert fates != [[(c.fate, c.deliver_t) for c in cs] for cs in run(spec, n=500, seed=8)]


def test_delay_line_order_and_ties():
    imp = Impairment(ImpairmentSpec(delay=0.01), link_rng(0, "l", "to_plant"))
    line = DelayLine()
    for k in range(5):
        for c in imp.offer(Frame(bytes([k])), 0.0):
            line.push(c)
    assert line.due(0.0099) == [] and line.next_due() == pytest.approx(0.01)
    assert [c.frame.data[0] for c in line.due(0.01)] == [0, 1, 2, 3, 4]
    assert len(line) == 0 and line.pop_due(1.0) is None


def test_null_spec():
    assert ImpairmentSpec().is_null and not ImpairmentSpec(loss=0.1).is_null
    out = run(ImpairmentSpec(), n=10)
    assert all(c[0].fate == "delivered" and c[0].deliver_t == c[0].send_t for c in out)


def test_bit_flips_do_not_shift_the_loss_pattern():
    """Corruption draws its bit positions from a stream of its own."""
    lost = []
    for p in (0.0, 0.5):
        out = run(ImpairmentSpec(loss=0.3, corrupt=p), n=300)
        lost.append([c[0].fate == "dropped" for c in out])
    assert lost[0] == lost[1]


def test_a_duplicate_has_its_own_record():
    out = run(ImpairmentSpec(duplicate=1.0, corrupt=1.0), n=5)
    for first, dup in out:
        assert first.fate == "corrupted" and dup.fate == "duplicated"
        assert first.meta is not dup.meta
        first.meta["rx_ok"] = False
        assert "rx_ok" not in dup.meta


def test_control_frames_pass_the_impairment_without_draws():
    from hil.impaired_link import ImpairedLink

    class Null:
        def close(self):
            pass

    down = Impairment(ImpairmentSpec(), link_rng(0, "l", "to_controller"))
    up = Impairment(ImpairmentSpec(loss=1.0), link_rng(0, "l", "to_plant"))
    seen = []
    link = ImpairedLink(Null(), down, up, lambda d, c: seen.append(c), clock=lambda: 0.0)
    link.accept(FRAME, 0.0, 0.0, {"control": True})
    link.accept(FRAME, 0.0, 0.0, {})
    assert up.frames == 1  # the control frame took no frame id and no draws
    assert [c.reason for c in link.due_to_plant(0.0)] == ["control"]
    assert [c.reason for c in seen] == ["loss"]


@pytest.mark.parametrize("reorder", [False, True])
def test_null_offer_is_the_drawn_path_without_its_draws(reorder):
    """A null spec's shortcut gives the copies the full path gives (same ids, times, fates,
    metas), send times that go back now and then included: FIFO keeps a copy behind the
    last delivery unless reordering is allowed."""
    rng = np.random.default_rng(7)
    sends = [float(t) for t in np.cumsum(rng.uniform(-0.004, 0.01, 400))]
    spec = ImpairmentSpec(reorder=reorder)
    fast, drawn = (Impairment(spec, link_rng(3, "can0", "to_plant")) for _ in range(2))
    drawn._null = False  # the general path, as every non-null spec takes it
    assert fast._null
    got, want = [], []
    for k, t in enumerate(sends):
        meta = {"seq": k} if k % 3 else None
        got += fast.offer(FRAME, t, meta, send_wall=k * 1e-3)
        want += drawn.offer(FRAME, t, dict(meta) if meta else None, send_wall=k * 1e-3)
    assert got == want and fast.frames == drawn.frames == len(sends)
    assert any(c.deliver_t != c.send_t for c in got) != reorder  # the clamp happened (or not)


def test_a_changed_spec_is_no_longer_null():
    imp = Impairment(ImpairmentSpec(), link_rng(0, "l", "to_plant"))
    imp.spec = ImpairmentSpec(loss=1.0)
    assert [c.fate for c in imp.offer(FRAME, 0.0)] == ["dropped"]
