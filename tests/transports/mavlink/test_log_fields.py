"""The log's fields of the loop's own messages (compiled per type in `fast_codec`) against
the generic field-by-field reading: the same dict (keys, order, values and their types) over
each field's whole range, NaN and infinities included, and for values of other types than
the field's (an int in a float field, numpy floats, a list with NaN in it)."""

from __future__ import annotations

import math

import numpy as np
import orjson
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mav

from hil.transports.mavlink import codec as mc
from hil.transports.mavlink import fast_codec


def _one(kind: str) -> st.SearchStrategy:
    if kind == "char":
        return st.binary(max_size=10)
    if kind in ("float", "double"):  # all of them: NaN, infinities, ints, numpy floats
        return st.one_of(st.floats(), st.integers(-5, 5), st.floats().map(np.float64),
                         st.just(math.nan), st.just(0.0))
    return st.one_of(st.integers(0, 255), st.floats(allow_nan=True))


def _message(cls: type) -> st.SearchStrategy:
    arrays = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    parts = [st.lists(_one(kind), min_size=arrays[name], max_size=arrays[name])
             if arrays[name] and kind != "char" else _one(kind)
             for name, kind in zip(cls.fieldnames, cls.fieldtypes, strict=True)]
    return st.tuples(*parts).map(lambda args: cls(*args))


def _typed(value: object) -> object:
    """A value with every element's type beside it (0 == 0.0 == False, but not in a log)."""
    if isinstance(value, dict):
        return [(k, _typed(v)) for k, v in value.items()]
    if isinstance(value, list):
        return [_typed(v) for v in value]
    return type(value).__name__, value if value == value else "nan"


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.sampled_from(fast_codec.FAST_TYPES).flatmap(_message))
def test_compiled_log_fields_are_the_generic_ones(msg) -> None:
    got, want = mc.log_fields(msg), mc.log_fields_generic(msg)
    assert type(msg) in fast_codec.LOG_FIELDS
    assert _typed(got) == _typed(want)
    opt = orjson.OPT_SERIALIZE_NUMPY
    assert orjson.dumps(got, option=opt) == orjson.dumps(want, option=opt)


def test_a_list_is_a_copy_and_nan_in_it_becomes_none() -> None:
    cov = [math.nan] + [0.0] * 20
    msg = mc.odometry(1.5, {"x": 1.0, "psi": 0.3})
    msg.pose_covariance = cov
    got = mc.log_fields(msg)
    assert got["pose_covariance"] == [None] + [0.0] * 20
    controls = [0.25] * 16
    cmd = mav.MAVLink_hil_actuator_controls_message(1, controls, 0, 0)
    fields = mc.log_fields(cmd)
    assert fields["controls"] == controls and fields["controls"] is not controls
    cmd.controls = [0.0] * 15 + [math.inf]
    assert mc.log_fields(cmd)["controls"] == [0.0] * 15 + [None]


def test_other_messages_take_the_generic_reading() -> None:
    msg = mav.MAVLink_debug_float_array_message(5, b"state", 3, [math.nan] + [1.0] * 57)
    assert type(msg) not in fast_codec.LOG_FIELDS
    assert mc.log_fields(msg) == mc.log_fields_generic(msg)
    assert mc.log_fields(msg)["name"] == "state" and mc.log_fields(msg)["data"][0] is None
