"""The bus codec: round trips for any values, and garbage never crashes a subscriber."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from modpack.bus import codec
from modpack.bus.codec import DecodeError
from modpack.bus.messages import BaseCommand, BridgeStatus, CameraFrame, JointCommand, JointState, ProcessStats, SimState

arrays = hnp.arrays(dtype=st.sampled_from([np.float64, np.float32, np.int32, np.uint8]),
                    shape=hnp.array_shapes(min_dims=0, max_dims=3, max_side=8))


@given(position=arrays, gripper=arrays, seq=st.integers(0, 2**63), stamp=st.floats(allow_nan=False))
def test_joint_command_round_trip(position, gripper, seq, stamp):
    msg = JointCommand(position=position, gripper=gripper, seq=seq, stamp=stamp)
    out = codec.decode(JointCommand, codec.encode(msg))
    assert out.seq == seq and out.stamp == stamp
    np.testing.assert_array_equal(out.position, position)
    assert out.position.dtype == position.dtype and out.position.shape == position.shape
    np.testing.assert_array_equal(out.gripper, gripper)


def test_a_new_layout_of_the_same_length_is_not_read_with_the_old_one():
    """Decoding remembers where the arrays of a message length sit; a message of that length
    laid out otherwise (other dtypes and shapes, same byte count) must still decode right."""
    first = JointCommand(position=np.arange(4.0), gripper=np.ones(2, np.float32))
    second = JointCommand(position=np.arange(2, dtype=np.float32), gripper=np.arange(4.0) + 10)
    third = JointCommand(position=np.arange(4.0) * 3, gripper=np.zeros(2, np.float32))
    data = [codec.encode(m) for m in (first, second, third)]
    assert len({len(d) for d in data}) == 1
    for msg, raw in zip((first, second, third, first), data + data[:1]):
        out = codec.decode(JointCommand, raw)
        for name in ("position", "gripper"):
            got, want = getattr(out, name), getattr(msg, name)
            assert got.dtype == want.dtype and got.shape == want.shape
            np.testing.assert_array_equal(got, want)


@given(x=st.floats(), y=st.floats(), yaw=st.floats())
def test_scalars_round_trip_including_nan(x, y, yaw):
    out = codec.decode(BaseCommand, codec.encode(BaseCommand(x=x, y=y, yaw=yaw)))
    for a, b in ((out.x, x), (out.y, y), (out.yaw, yaw)):
        assert (np.isnan(a) and np.isnan(b)) or a == b


@given(text=st.text(), n=st.integers(-(2**63), 2**63 - 1))
def test_strings_and_ints(text, n):
    msg = ProcessStats(process=text, rate_hz=1.0, target_hz=2.0, period_err_p50_ms=0.0, period_err_p99_ms=0.0,
                       gap_max_ms=0.0, stall_max_ms=0.0, stall_budget_s=1.0, control=False, overruns=n, ticks=0, streams='{"received": {}, "sent": {}}',
                       status="ok")
    out = codec.decode(ProcessStats, codec.encode(msg))
    assert out.process == text and out.overruns == n


@settings(max_examples=300)
@given(data=st.binary(max_size=300))
def test_garbage_raises_decode_error_only(data):
    with pytest.raises(DecodeError):
        codec.decode(JointState, data)
        raise DecodeError("decoded garbage by chance")  # a random blob that parses is also fine


def test_wrong_type_is_rejected():
    data = codec.encode(BaseCommand(x=0.0, y=0.0, yaw=0.0))
    with pytest.raises(DecodeError, match="expected JointCommand, got BaseCommand"):
        codec.decode(JointCommand, data)


def test_truncated_frame_is_rejected():
    data = codec.encode(CameraFrame(capture_stamp=1.0, image=np.zeros((4, 4, 3), np.uint8)))
    with pytest.raises(DecodeError):
        codec.decode(CameraFrame, data[:-1])
    with pytest.raises(DecodeError):
        codec.decode(CameraFrame, data + b"x")


def test_object_arrays_do_not_travel():
    with pytest.raises(TypeError):
        codec.encode(JointCommand(position=np.array([object()]), gripper=np.zeros(0)))


# --------------------------------------------------------------------------- JSON fields
def _stats(streams: str) -> bytes:
    return codec.encode(ProcessStats(process="bridge", rate_hz=500.0, target_hz=500.0, period_err_p50_ms=0.1,
                                     period_err_p99_ms=0.2, gap_max_ms=2.0, stall_max_ms=0.0, stall_budget_s=1.0, control=True, overruns=0, ticks=10,
                                     streams=streams, status="ok"))


def test_json_reports_that_match_their_schema_decode():
    from modpack.bus.session import StreamStats

    summary = StreamStats().summary(0.0)  # what a real subscriber sends (nulls before any message)
    streams = json.dumps({"received": {"cmd/base": summary}, "sent": {"state/base": 7}})
    assert codec.decode(ProcessStats, _stats(streams)).streams == streams
    row = {"state": "tracking", "accepted": 3, "rejected": 0, "clamped": 1, "last_reject": None}
    report = json.dumps({"left_arm": row, "base": {**row, "last_reject": "nan in x", "new_field": 1}})
    assert codec.decode(BridgeStatus, codec.encode(BridgeStatus(report=report))).report == report
    assert codec.decode(BridgeStatus, codec.encode(BridgeStatus(report=""))).report == ""  # nothing yet


@pytest.mark.parametrize("msg", [
    BridgeStatus(report='{"left_arm": 5}'),  # issue 16: aborted the dashboard (TypeError)
    BridgeStatus(report='{"left_arm": {"state": "tracking", "accepted": "5", "rejected": 0, "clamped": 0, "last_reject": null}}'),
    BridgeStatus(report='{"left_arm": {"state": "tracking", "accepted": -1, "rejected": 0, "clamped": 0, "last_reject": null}}'),
    BridgeStatus(report="[1, 2]"),
    BridgeStatus(report="{not json"),
    SimState(seed=1, sim_time=0.0, qpos=np.zeros(3), mocap=np.zeros((0, 7)), task='{"success": "yes"}'),
])
def test_a_json_report_off_its_schema_is_a_decode_error(msg):
    with pytest.raises(DecodeError, match="JSON"):
        codec.decode(type(msg), codec.encode(msg))


@pytest.mark.parametrize("streams", ['{"sent": 5}', '{"received": {}, "sent": {"x": "5"}}', '{"received": {"x": {}}, "sent": {}}'])
def test_spoofed_stream_counters_are_a_decode_error(streams):
    with pytest.raises(DecodeError, match="ProcessStats.streams"):  # issue 16: lost the summary (AttributeError)
        codec.decode(ProcessStats, _stats(streams))
