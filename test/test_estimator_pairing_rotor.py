"""The rotor preset through the estimator node's early pairing (test_estimator_pairing.py for
the actuator): the input u = Ω²[cos, sin] of a shaft message depends on the measurement
stamp (the angle advanced from the shaft stamp), so the provisional input of measurement k
(shaft k−1 advanced to t_k) differs from the final one (shaft k) and ``set_input`` replaces it
at every step. In-process node fed a rotor bag's messages in random interleavings of the two
streams: the published θ and NIS (every 4th estimate, θ only: the rotor adapter's defaults)
equal the offline ``ParameterEKF.step`` over ``read_rotor_bag`` bit for bit."""
from __future__ import annotations

import random

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from _inprocess import RecordingPub, estimator_node  # noqa: E402

K = 600            # samples of the bag used (0.3 s at 2 kHz)


@pytest.fixture(scope="module")
def bag():
    from fdi_ros.paramfile import bag_path

    try:
        return bag_path("rotor_unbalance_change")
    except FileNotFoundError:
        pytest.skip("rotor bag not present (run 'fdi rotor make-bags')")


@pytest.fixture(scope="module")
def streams(bag):
    from fdi_ros.bagio.rotor_bag import DISPLACEMENTS, SHAFT, open_bag

    r = open_bag(bag)
    ms, cs = [], []
    try:
        for conn, _, raw in r.messages():
            if conn.topic in (DISPLACEMENTS, SHAFT):
                m = r.deserialize(raw, conn.msgtype)
                (ms if conn.topic == DISPLACEMENTS else cs).append(m)
    finally:
        r.close()
    key = lambda m: m.header.stamp.sec * 10**9 + m.header.stamp.nanosec  # noqa: E731
    ms.sort(key=key)
    cs.sort(key=key)
    return ms[:K], cs[:K]


@pytest.fixture(scope="module")
def node(ros_module_env):
    with estimator_node("rotor") as n:
        yield n


@pytest.fixture(scope="module")
def reference(bag, node):
    from fdi_ros.bagio.rotor_bag import read_rotor_bag
    from fdi_ros.estimation.ekf import ParameterEKF

    d = read_rotor_bag(bag)
    ekf = ParameterEKF(node.config)
    out = []
    for i in range(K):
        r = ekf.step(float(d.t[i]), d.y[i], d.u[i])
        if i % node.p["publish_every"] == 0:
            out.append((r.z[ekf.nx:].copy(), r.nis))
    return out


@pytest.mark.parametrize("seed", [None, 0, 1, 2])
def test_rotor_any_order_gives_the_offline_results(node, streams, reference, monkeypatch, seed):
    import fdi_ros.nodes._common as common   # what the estimator encodes with

    monkeypatch.setattr(common, "encode_estimate_cdr",
                        lambda sec, nsec, r, hw, epoch_ns: (r.z.copy(), r.nis))
    pub = RecordingPub()
    monkeypatch.setattr(node, "pub", pub)
    node._init_state()
    node.ekf.reset()
    calls = []
    real = node.ekf.set_input
    monkeypatch.setattr(node.ekf, "set_input", lambda u: (calls.append(1), real(u))[1])
    ms, cs = streams
    if seed is None:                 # the replay's order: each measurement, then its shaft
        events = [e for pair in zip(ms, cs) for e in (("m", pair[0]), ("c", pair[1]))]
    else:
        rng = random.Random(seed)
        events, i, j = [], 0, 0
        while i < K or j < K:
            if j >= K or (i < K and rng.random() < 0.5):
                events.append(("m", ms[i]))
                i += 1
            else:
                events.append(("c", cs[j]))
                j += 1
    for kind, m in events:
        (node.on_command if kind == "c" else node.on_measurement)(m)
    node._apply(node.pairer.flush())
    got = pub.got
    assert node.counts["processed"] == K and node.counts["commands_held"] == 0
    assert len(got) == len(reference)
    for (z, nis), (zr, nisr) in zip(got, reference):
        assert np.array_equal(z, zr) and nis == nisr
    if seed is None:
        assert len(calls) == K - 1   # the provisional input replaced at every step but the first
