"""The estimator node's pairing without waiting for the measurement's own command.

The estimate of measurement k depends on the commands before t_k only, so the node steps
measurement k as soon as the command of t_{k-1} is final and replaces the provisional
command it stored by the final one (``ParameterEKF.set_input``) before the next step. The
node is built in-process and fed messages by calling its callbacks directly in chosen
orders (no DDS, no timing): every order of the two streams must give the offline core's
results bit for bit; a late command replaces the provisional one; a malformed late command
holds the last valid one; a stream without commands at the start waits as before; and the
estimate is published in the measurement's own callback once a command has been seen.
"""
from __future__ import annotations

import math
import random
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from fdi_ros.nodes.adapters import RawJointState, _Header, _Stamp  # noqa: E402
from _inprocess import RecordingPub, estimator_node  # noqa: E402

N = 240                       # samples of set4 used
T_NS = 10_000_000


def meas(t_ns, n_m, s_m):
    return RawJointState(_Header(_Stamp(t_ns // 10**9, t_ns % 10**9), "actuator"),
                         ["motor", "servo"], (math.nan, s_m), (n_m, math.nan), ())


def cmd(t_ns, n_ref):
    return RawJointState(_Header(_Stamp(t_ns // 10**9, t_ns % 10**9), "actuator"),
                         ["motor"], (), (n_ref,), ())


@pytest.fixture(scope="module")
def data():
    from fdi_ros.bagio.actuator_bag import read_actuator_bag
    from fdi_ros.paramfile import bag_path

    d = read_actuator_bag(bag_path("set4"))
    t_ns = [1_000_000_000 + k * T_NS for k in range(N)]
    return t_ns, np.asarray(d.n_m[:N], float), np.asarray(d.s_m[:N], float), \
        np.asarray(d.n_ref[:N], float)


@pytest.fixture(scope="module")
def node(ros_module_env):
    with estimator_node("ekf_nl") as n:
        yield n


@pytest.fixture
def fresh(node, monkeypatch):
    """The node with a fresh state; its estimates captured as StepResults (copied)."""
    import fdi_ros.nodes._common as common   # what the estimator encodes with

    monkeypatch.setattr(common, "encode_estimate_cdr",
                        lambda sec, nsec, r, hw, epoch_ns: (sec * 10**9 + nsec, r.t, r.z.copy(),
                                                            np.array(r.sigma), np.array(r.innovation),
                                                            r.nis))
    pub = RecordingPub()
    monkeypatch.setattr(node, "pub", pub)
    node._init_state()
    node.ekf.reset()
    return node, pub.got


def offline(node, t_ns, n_m, s_m, U, first=0, t0=None):
    """The core run: ParameterEKF.step over the samples from ``first`` (time from ``t0``)."""
    from fdi_ros.estimation.ekf import ParameterEKF

    ekf = ParameterEKF(node.config)
    alpha = node.adapter.alpha
    t0 = t_ns[0] if t0 is None else t0
    out = []
    for k in range(first, len(t_ns)):
        r = ekf.step((t_ns[k] - t0) / 1e9, np.array([n_m[k], s_m[k] / alpha]), np.array([U[k]]))
        out.append((t_ns[k], r.t, r.z.copy(), np.array(r.sigma), np.array(r.innovation), r.nis))
    return out


def same(got, ref):
    assert len(got) == len(ref)
    for a, b in zip(got, ref):
        assert a[0] == b[0] and a[1] == b[1] and a[5] == b[5], (a[0], b[0], a[5], b[5])
        for i in (2, 3, 4):
            assert np.array_equal(a[i], b[i]), (a[0], i)


def feed(node, events):
    for kind, m in events:
        (node.on_command if kind == "c" else node.on_measurement)(m)


def test_set_input_equals_passing_the_command_to_step(data):
    from fdi_ros.estimation.config import EKFConfig
    from fdi_ros.estimation.ekf import ParameterEKF, RejectedSample
    from fdi_ros.paramfile import config_path, load_params

    t_ns, n_m, s_m, U = data
    for backend in ("numba", "numpy"):
        cfg = EKFConfig.from_dict(dict(load_params(config_path("ekf_nl"), "estimator"),
                                       backend=backend))
        a, b = ParameterEKF(cfg), ParameterEKF(cfg)
        for k in range(60):
            t = k * 0.01
            y = np.array([n_m[k], s_m[k] / a.model.params.alpha])
            ra = a.step(t, y, np.array([U[k]]))
            rb = b.step(t, y, np.array([U[k] + 123.0]))     # a provisional command ...
            b.set_input([U[k]])                              # ... replaced by the final one
            assert np.array_equal(ra.z, rb.z) and ra.nis == rb.nis
            assert np.array_equal(a.P, b.P) and np.array_equal(a.u, b.u)
        z, P, u = b.z.copy(), b.P.copy(), b.u.copy()
        for bad, needle in (([1.0, 2.0], "command has 2 values, expected 1"),
                            ([], "command has 0 values, expected 1"),
                            ([math.nan], "command contains NaN or inf"),
                            ([math.inf], "command contains NaN or inf"),
                            (["x"], "command is not numeric")):
            with pytest.raises(RejectedSample, match=needle):
                b.set_input(bad)
            assert np.array_equal(b.z, z) and np.array_equal(b.P, P) and np.array_equal(b.u, u)
        ra = a.step(0.6, np.array([n_m[60], s_m[60] / a.model.params.alpha]), np.array([U[60]]))
        rb = b.step(0.6, np.array([n_m[60], s_m[60] / a.model.params.alpha]), np.array([U[60]]))
        assert np.array_equal(ra.z, rb.z) and ra.nis == rb.nis


def test_replay_order_publishes_in_the_measurement_callback(fresh, data):
    node, got = fresh
    t_ns, n_m, s_m, U = data
    for k in range(N):
        node.on_measurement(meas(t_ns[k], n_m[k], s_m[k]))
        # the first measurement waits for its command (none seen yet); then every estimate
        # is out before the command of its stamp arrives
        assert len(got) == (k if k == 0 else k + 1)
        node.on_command(cmd(t_ns[k], U[k]))
        assert len(got) == k + 1 and not node.pending
    same(got, offline(node, t_ns, n_m, s_m, U))
    c = node.counts
    assert (c["processed"], c["commands_held"], c["no_command"], c["rejected"]) == (N, 0, 0, 0)


@pytest.mark.parametrize("seed", range(6))
def test_any_order_of_the_two_streams_gives_the_offline_results(fresh, data, seed):
    """Random interleavings (each stream in order, commands up to several samples late or
    early, some commands lost: the latest earlier one applies, as offline)."""
    node, got = fresh
    t_ns, n_m, s_m, U = data
    rng = random.Random(seed)
    lost = set(rng.sample(range(1, N), 12))
    ms = [("m", meas(t_ns[k], n_m[k], s_m[k])) for k in range(N)]
    cs = [("c", cmd(t_ns[k], U[k])) for k in range(N) if k not in lost]
    events, i, j = [], 0, 0
    while i < len(ms) or j < len(cs):
        take_m = j >= len(cs) or (i < len(ms) and rng.random() < 0.5)
        if take_m:
            events.append(ms[i])
            i += 1
        else:
            events.append(cs[j])
            j += 1
    feed(node, events)
    node._apply(node.pairer.flush())  # the end of the streams (the timer would hold)
    ck = [k for k in range(N) if k not in lost]
    Uoff = [U[max(c for c in ck if c <= k)] for k in range(N)]
    same(got, offline(node, t_ns, n_m, s_m, Uoff))


def test_late_command_replaces_the_provisional_one(fresh, data):
    """Command k arrives after measurement k+1 (which waits for it, stepped when command k
    arrives, with command k as its provisional one): the estimates equal the offline run;
    the provisional commands were replaced through set_input."""
    node, got = fresh
    t_ns, n_m, s_m, U = data
    calls = []
    real = node.ekf.set_input
    node.ekf.set_input = lambda u: (calls.append(list(u)), real(u))[1]
    try:
        events = []
        for k in range(N):
            events.append(("m", meas(t_ns[k], n_m[k], s_m[k])))
            if k >= 1:
                events.append(("c", cmd(t_ns[k - 1], U[k - 1])))
        events.append(("c", cmd(t_ns[N - 1], U[N - 1])))
        feed(node, events)
    finally:
        del node.ekf.set_input
    same(got, offline(node, t_ns, n_m, s_m, U))
    assert calls and not node.pending and node.pairer.open is None
    assert node.counts["commands_held"] == 0


def test_malformed_late_command_holds_the_last_valid_one(fresh, data):
    node, got = fresh
    t_ns, n_m, s_m, U = data
    bad = {40, 41, 90}
    for k in range(N):
        node.on_measurement(meas(t_ns[k], n_m[k], s_m[k]))
        node.on_command(cmd(t_ns[k], math.nan if k in bad else U[k]))
    Uoff = list(U)
    for k in sorted(bad):
        Uoff[k] = Uoff[k - 1]
    same(got, offline(node, t_ns, n_m, s_m, Uoff))
    assert node.counts["commands_held"] == len(bad)
    assert node.counts["processed"] == N


def test_no_command_start_waits_then_drops_as_offline(fresh, data):
    """Commands start at sample 5 (arriving after measurement 7): measurements 0..4 have no
    command at or before them (not used, counted), the filter starts at 5 with the time
    origin at measurement 0, as before."""
    node, got = fresh
    t_ns, n_m, s_m, U = data
    for k in range(8):
        node.on_measurement(meas(t_ns[k], n_m[k], s_m[k]))
    assert got == [] and len(node.pending) == 8
    for k in range(5, N):
        node.on_command(cmd(t_ns[k], U[k]))
        if k + 3 < N:
            node.on_measurement(meas(t_ns[k + 3], n_m[k + 3], s_m[k + 3]))
    same(got, offline(node, t_ns, n_m, s_m, U, first=5, t0=t_ns[0]))
    assert node.counts["no_command"] == 5 and node.counts["processed"] == N - 5


def test_silent_command_stream_is_held_after_the_timeout(fresh, data):
    """The command stream stops: the estimates still come at once (with the provisional
    command), and the pairing timer holds the last command for each, counted, as before."""
    node, got = fresh
    t_ns, n_m, s_m, U = data
    node.p["pairing_timeout"] = 0.01
    node._init_state()                 # the pairer takes its window from the parameters
    try:
        for k in range(50):
            node.on_measurement(meas(t_ns[k], n_m[k], s_m[k]))
            if k < 45:
                node.on_command(cmd(t_ns[k], U[k]))
        assert len(got) == 46 and len(node.pending) == 4   # 45 stepped, 46..49 wait
        time.sleep(0.03)
        node.on_pairing_timer()
        assert len(got) == 50 and not node.pending and node.pairer.open is None
        assert node.counts["commands_held"] == 5
    finally:
        node.p["pairing_timeout"] = 0.1
    Uoff = [U[min(k, 44)] for k in range(50)]
    same(got, offline(node, t_ns[:50], n_m, s_m, Uoff))
