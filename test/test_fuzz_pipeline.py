"""Fuzz of the estimator → detector pipeline, launch-free: every bad-message kind of issue 19
mixed into real bags, then a clean bag, which must be diagnosed exactly as offline.

The estimator node is built in-process (``_inprocess``: the node class as the process builds
it, its publisher replaced by a recorder) and fed RawJointState messages through its
callbacks; the estimates it publishes (CDR bytes) are decoded and decided by the detector core
with the detector node's reset rule (new epoch, reset flag or stamp going back). The seeded
stream: set3 with a random interleaving, one stale command, set3 looped with a disordered
seam, 200 commands alone, set4 with a command +1 h, a header-less empty JointState, one
measurement 0.1 s late and one 0.1 s early, NaN/inf/wrong-size/other-order measurements, a
NaN command, repeats, a +10⁶ s stamp and lost messages; then set4 clean. Its 300 samples'
levels and estimates must equal ``offline_statuses`` (``fdi eval``'s core) at every stamp.
Also: the loss identity through the node under a 10,020-message burst.
"""
from __future__ import annotations

import math
import random

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from fdi_ros.nodes.adapters import RawJointState, _Header, _Stamp  # noqa: E402
from _inprocess import RecordingPub, estimator_node  # noqa: E402

DROPS = ("out_of_order", "duplicates", "stale_stamps", "future_stamps", "no_command",
         "reset_discarded")


def _h(t_ns):
    return _Header(_Stamp(t_ns // 10**9, t_ns % 10**9), "actuator")


def meas(t_ns, n_m, s_m, names=("motor", "servo")):
    return RawJointState(_h(t_ns), list(names), (math.nan, s_m), (n_m, math.nan), ())


def cmd(t_ns, v):
    return RawJointState(_h(t_ns), ["motor"], (), (v,), ())


def bag_msgs(name):
    from fdi_ros.bagio.actuator_bag import read_actuator_bag
    from fdi_ros.paramfile import bag_path

    d = read_actuator_bag(bag_path(name))
    st = d.t0_ns + np.round(d.t * 1e9).astype(np.int64)
    return [(("m", meas(int(t), float(a), float(b))), ("c", cmd(int(t), float(u))))
            for t, a, b, u in zip(st, d.n_m, d.s_m, d.n_ref)]


def interleave(pairs, rng, lag=5):
    ms, cs = [p[0] for p in pairs], [p[1] for p in pairs]
    out, i, j = [], 0, 0
    while i < len(ms) or j < len(cs):
        if j >= len(cs) or (i < len(ms) and i - j < lag and (j - i >= lag or rng.random() < 0.5)):
            out.append(ms[i])
            i += 1
        else:
            out.append(cs[j])
            j += 1
    return out


def fuzz_stream(rng):
    nan, inf = math.nan, math.inf
    s3, s4 = bag_msgs("set3"), bag_msgs("set4_nofault")
    out = interleave(s3, rng)
    out.append(("c", cmd(1_000_000_000, 7.0)))                        # one stale command
    loop = interleave(s3, rng)                                         # seam: measurements first
    firsts = [e for e in loop[:12] if e[0] == "m"][:3]
    out += firsts + [e for e in loop if e not in firsts]
    out += [("c", cmd(k * 10_000_000, -50.0)) for k in range(200)]     # commands only
    body = interleave(s4, rng)
    ms = 1_000_000
    bad = {   # body index -> messages, stamped from the latest measurement h
        40: lambda h: [("c", cmd(h + 3600 * 10**9, 99.0))],                 # +1 h command
        60: lambda h: [("m", RawJointState(_h(0), [], (), (), ()))],          # header-less, empty
        80: lambda h: [("m", meas(h - 100 * ms, 0.1, 0.0))],                  # 0.1 s late
        100: lambda h: [("m", meas(h + 100 * ms, 0.1, 0.0))],                 # 0.1 s early
        110: lambda h: [("m", meas(h - 1500 * ms, 0.1, 0.0))],                # stale
        120: lambda h: [("m", meas(h + 5, nan, 0.0))],                        # NaN, off-grid
        140: lambda h: [("m", meas(10**15, 0.0, 0.0))],                       # +10^6 s
        150: lambda h: [("c", cmd(h - 2000 * ms, 3.0))],                      # stale command
        160: lambda h: [("c", cmd(h + 1 * ms, nan))],                         # NaN command
        180: lambda h: [("m", RawJointState(_h(h + 3), ["motor", "servo"], (nan,), (0.1, nan), ()))],
        200: lambda h: [("m", RawJointState(_h(h + 7), ["servo", "motor"], (0.0, nan), (nan, inf), ()))],
    }
    h = 0
    for k, e in enumerate(body):
        if rng.random() < 0.01:
            continue                                                   # lost
        out.append(e)
        if e[0] == "m":
            h = e[1].header.stamp.sec * 10**9 + e[1].header.stamp.nanosec
        if rng.random() < 0.01:
            out.append(e)                                              # repeated
        if k in bad:
            out += bad[k](h)
    return out


@pytest.fixture(scope="module")
def node(ros_module_env):
    with estimator_node("ekf_nl") as n:
        yield n


@pytest.fixture
def fresh(node, monkeypatch):
    pub = RecordingPub()
    monkeypatch.setattr(node, "pub", pub)
    node._init_state()
    node.ekf.reset()
    return node, pub.got


def feed(node, events):
    for kind, m in events:
        (node.on_command if kind == "c" else node.on_measurement)(m)


def identity(c, waiting=0):
    return c["processed"] + c["rejected"] + sum(c[k] for k in DROPS) + waiting == c["measurements"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_clean_bag_after_the_fuzz_is_diagnosed_as_offline(fresh, seed):
    from fdi_ros.nodes._common import decode_estimate_cdr
    from fdi_ros.nodes.detector import build_detector
    from fdi_ros.nodes.reference import offline_statuses
    from fdi_ros.paramfile import bag_path

    node, got = fresh
    rng = random.Random(seed)
    feed(node, fuzz_stream(rng))
    n_before = len(got)
    feed(node, interleave(bag_msgs("set4"), rng))
    node._apply(node.pairer.flush())
    c = node.counts
    assert identity(c) and node.pairer.unaccounted() == 0, c
    for k in ("stale_stamps", "future_stamps", "out_of_order", "duplicates", "commands_stale",
              "commands_future", "time_jump_resets"):
        assert c[k] >= 1, (k, c)
    decoded = [decode_estimate_cdr(b) for b in got]
    first = max(i for i, d in enumerate(decoded) if d[3])             # the clean bag's start
    assert first >= n_before - 5
    det, _ = build_detector({"preset": "detector_ekf_nl"})
    online, epoch, last = [], None, None
    for d in decoded:
        t_ns, est, nis, reset, t, ep = d
        if reset or ep != epoch or (last is not None and t_ns < last):
            det.reset()
        epoch, last = ep, t_ns
        out = det.step(t, est, nis)
        online.append((t_ns, {s.fault: (int(s.level), est[s.param][0], est[s.param][1])
                              for s in out}))
    ref = offline_statuses(bag_path("set4"), {"preset": "ekf_nl"}, {"preset": "detector_ekf_nl"})
    clean = online[first:]
    assert len(clean) == len(ref) == 300
    for (ta, a), (tb, b) in zip(clean, ref):
        assert ta == tb and a == b, (ta, a, b)
    levels = [max(v[0] for v in d.values()) for _, d in clean]
    assert 2 in levels and 0 in levels                                  # alarms and OK seen


def test_loss_identity_through_the_node_under_a_burst(fresh):
    """10,020 measurements with their commands, most lost in runs (a queue overflowing):
    sent = measurements − duplicates + missing_samples (between the first and the last
    sample received), and every received measurement is
    processed, rejected or dropped by reason (the status's counters)."""
    node, got = fresh
    rng = random.Random(7)
    s4 = bag_msgs("set4_nofault")
    sent, kept = 10_020, []
    k = 0
    while k < sent:
        if rng.random() < 0.02:
            k += rng.randint(1, 90)                                      # lost run
            continue
        m, c_ = s4[k % 300]
        t = k * 10_000_000 + 5 * 10**9
        kept.append(("m", meas(t, m[1].velocity[0], m[1].position[1])))
        kept.append(("c", cmd(t, c_[1].velocity[0])))
        k += 1
    kept.insert(1001, kept[1000])                                       # one repeat
    feed(node, kept)
    node._apply(node.pairer.flush())
    c = node.counts
    print(f"burst through the node: sent {sent}, received {c['measurements']}, processed "
          f"{c['processed']}, rejected {c['rejected']}, missing {c['missing_samples']} in "
          f"{c['gaps']} gaps, {c['time_jump_resets']} resets")
    assert identity(c), c
    ts = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for kind, m in kept if kind == "m"]
    span = (ts[-1] - ts[0]) // 10_000_000 + 1     # losses before the first and after the
    assert span > sent - 200                      # last received sample cannot be seen
    assert c["measurements"] - c["duplicates"] + c["missing_samples"] == span, c
    assert c["gaps"] > 50 and c["time_jump_resets"] == 0 and len(got) == c["processed"]
