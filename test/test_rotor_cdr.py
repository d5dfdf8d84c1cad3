"""The Python CDR writer/reader of ``DiagnosticArray`` (``fdi_ros.nodes.cdr``, the rotor nodes'
``raw_cdr`` path) against rclpy's serialiser: the same messages, field for field."""
from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from fdi_ros.estimation.ekf import StepResult  # noqa: E402
from fdi_ros.nodes import cdr  # noqa: E402
from fdi_ros.nodes._common import (decode_estimate, decode_estimate_cdr, encode_estimate,  # noqa: E402
                                   encode_estimate_cdr)


def _fields(msg):
    return (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id,
            [(s.level, s.name, s.message, s.hardware_id, [(kv.key, kv.value) for kv in s.values])
             for s in msg.status])


def _typed(sec, nsec, statuses, frame=""):
    m = DiagnosticArray()
    m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = sec, nsec, frame
    m.status = [DiagnosticStatus(level=bytes([lv]), name=n, message=msg, hardware_id=hw,
                                 values=[KeyValue(key=k, value=v) for k, v in vals])
                for lv, n, msg, hw, vals in statuses]
    return m


CASES = [
    (0, 0, [], ""),
    (1797180597, 283777627, [(0, "estimate", "estimate", "rotor", [("a", "1.0"), ("bb", "")])], ""),
    (5, 999999999, [(2, "detector: unbalance", "ERROR: ‖z‖ 7.1 > 5", "rotor",
                     [("estimate", "0.00012"), ("param", "theta_c,theta_s"), ("x" * 7, "nan")]),
                    (3, "d", "", "", []), (1, "ab", "abc", "abcd", [("k", "v" * 13)])], "frame_x"),
]


@pytest.mark.parametrize("case", CASES)
def test_encode_equals_rclpy(case):
    sec, nsec, statuses, frame = case
    b = cdr.encode_array(sec, nsec, statuses, frame)
    m = deserialize_message(b, DiagnosticArray)
    assert _fields(m) == _fields(_typed(sec, nsec, statuses, frame))
    # the same length up to rclpy's trailing alignment (its padding bytes are not zeroed,
    # so the bytes themselves are not compared)
    ref = serialize_message(_typed(sec, nsec, statuses, frame))
    assert 0 <= len(ref) - len(b) < 8


@pytest.mark.parametrize("case", CASES)
def test_parse_rclpy_bytes(case):
    sec, nsec, statuses, frame = case
    got = cdr.parse_array(serialize_message(_typed(sec, nsec, statuses, frame)))
    assert got == (sec, nsec, [(lv, n, msg, hw, dict(vals)) for lv, n, msg, hw, vals in statuses])


def test_parse_rejects_garbage():
    assert cdr.parse_array(b"") is None
    assert cdr.parse_array(b"\x00\x00\x00\x00" + b"\x00" * 20) is None      # big-endian
    b = cdr.encode_array(1, 2, CASES[2][2])
    assert cdr.parse_array(b[:-7]) is None


def test_estimate_roundtrip():
    rng = np.random.default_rng(0)
    r = StepResult(t=0.1235, z=rng.standard_normal(4) * 1e-4, sigma=np.abs(rng.standard_normal(4)),
                   innovation=rng.standard_normal(4), S=rng.standard_normal((4, 4)), nis=1.5,
                   names=("theta_c", "theta_s", "kb_n2", "kb_n10"),
                   output_names=("n3_y", "n3_z", "n9_y", "n9_z"), reset=True)
    r.S[0, 0] = math.nan
    typed = encode_estimate(_typed(17, 5, []).header.stamp, r, "rotor", epoch_ns=123)
    raw = encode_estimate_cdr(17, 5, r, "rotor", epoch_ns=123)
    assert _fields(deserialize_message(raw, DiagnosticArray)) == _fields(typed)
    a, b = decode_estimate(typed), decode_estimate_cdr(raw)
    assert repr(a) == repr(b)            # nan-aware equality
    assert b[0] == 17 * 1_000_000_000 + 5 and b[3] is True and b[5] == 123
    assert decode_estimate_cdr(cdr.encode_array(1, 2, [(0, "other", "", "", [])])) is None
    assert decode_estimate_cdr(b"xx") is False
