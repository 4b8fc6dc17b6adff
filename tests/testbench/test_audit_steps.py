"""The audit's batch read of /timing/step fields says of each message what the one-message
read says, also of odd payloads (a field missing, not a number, twice, overrun twice)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from testbench.audit.steps import step_fields, step_one

ODD = [b'{"k":1,"step_wall_ms":0.2,"overrun":false,"lateness_ms":0.01}',
       b'{"k":2,"step_wall_ms":null,"overrun":true,"lateness_ms":"x"}',
       b'{"k":3,"overrun":true,"overrun":true}', b"", b"{}",
       b'{"lateness_ms":,"lateness_ms":7,"step_wall_ms":1e3}',
       b'{"step_wall_ms":1_0,"lateness_ms":-0.5}', b'"overrun":true"overrun":true']


def _same(a: list[float], b: list[float]) -> bool:
    return all((math.isnan(x) and math.isnan(y)) or x == y for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("seed", range(30))
def test_batch_says_what_each_message_says(seed: int) -> None:
    rng = random.Random(seed)
    payloads = [rng.choice(ODD) if rng.random() < 0.3 else
                b'{"k":%d,"t":%r,"step_wall_ms":%r,"overrun":%s,"lateness_ms":%r}'
                % (i, i * 0.005, rng.random(), b"true" if rng.random() < 0.01 else b"false",
                   rng.gauss(0, 1)) for i in range(rng.randrange(0, 300))]
    if seed % 3 == 0:  # the usual batch: every message well formed
        payloads = [p for p in payloads if p not in ODD]
    data = b"HEAD" + b"".join(b"<sep>" + p for p in payloads)
    start, pos = [], 4
    for p in payloads:
        start.append(pos + 5)
        pos += 5 + len(p)
    st = np.array(start, dtype=np.int64)
    en = st + np.array([len(p) for p in payloads], dtype=np.int64)
    n, overruns, late, wall = step_fields(data, st, en)
    each = [step_one(p) for p in payloads]
    assert n == len(payloads)
    assert overruns == sum(e[0] for e in each)
    assert _same(late, [e[1] for e in each]) and _same(wall, [e[2] for e in each])


PLAIN = b'{"k":%d,"t":0.005,"step_wall_ms":0.2,"overrun":false,"lateness_ms":%r}'
# each passes some of the one-call read's checks; each must read as the search reads it
TRICKY = [b'{"lateness\\u005fms":1.5,"x":{"lateness_ms":2.5},"step_wall_ms":0.1}',
          b'{"lateness_ms" :1.5,"step_wall_ms":0.1}', b'{"lateness_ms": 1.5 ,"step_wall_ms":0.1}',
          b'{"lateness_ms":1,"step_wall_ms":0.1}', b'{"lateness_ms":-0,"step_wall_ms":0.1}',
          b'{"lateness_ms":true,"step_wall_ms":0.1}', b'{"lateness_ms":null,"step_wall_ms":0.1}',
          b'{"s":"x\\"lateness_ms\\":9","lateness_ms":1.5,"step_wall_ms":0.1}',
          b'{"x\\"lateness_ms":5.5,"lateness_ms":1.5,"step_wall_ms":0.1}',
          b'{"lateness_ms":1.5,"lateness_ms":2.5,"step_wall_ms":0.1}',
          b'{"x":{"lateness_ms":2.5},"step_wall_ms":0.1}',
          b'{"s":"\\"overrun\\":true","overrun":true,"lateness_ms":1.5,"step_wall_ms":0.1}',
          b'{"lateness_ms":1e400,"step_wall_ms":-1e-400}',
          b'{"lateness_ms":2.2250738585072011e-308,"step_wall_ms":0.1000000000000000055511151231}',
          b'{"lateness_ms":[1.5],"step_wall_ms":0.1}', b'[1.5]', b'{"a":"\n"}',
          b'{"lateness_ms":1.5,"step_wall_ms":0.1', b'"lateness_ms":1.5,"step_wall_ms":0.1}']


@pytest.mark.parametrize("tricky", TRICKY)
def test_an_odd_payload_among_plain_ones_reads_as_alone(tricky: bytes) -> None:
    rng = random.Random(len(tricky))
    payloads = [PLAIN % (i, rng.gauss(0, 1)) for i in range(50)]
    payloads.insert(rng.randrange(50), tricky)
    data = b"".join(payloads)
    en = np.cumsum([len(p) for p in payloads])
    n, overruns, late, wall = step_fields(data, en - [len(p) for p in payloads], en)
    each = [step_one(p) for p in payloads]
    assert overruns == sum(e[0] for e in each)
    assert _same(late, [e[1] for e in each]) and _same(wall, [e[2] for e in each])


def test_plain_payloads_take_the_one_call_read() -> None:
    """The fast read is taken for the shape our writer gives (else the test above proves
    nothing of it)."""
    from testbench.audit.steps import _SEP, _decoded

    payloads = [PLAIN % (i, i * 0.1) for i in range(10)]
    assert _decoded(payloads, _SEP.join(payloads)) is not None
