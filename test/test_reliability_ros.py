"""Reliability through ROS (issue 6): bad input, killed/restarted nodes, QoS drops, divergence.

Nodes run as separate processes in a per-test ROS domain (conftest), LOCALHOST discovery,
all waits on conditions with timeouts. Cases:

- a hand-made bag with ±inf, an empty message, a missing name, wrongly sized arrays, names
  in another order, a repeated stamp, a far-future outlier stamp, a forward time jump that
  continues (a new recording), late commands: exact counters in the estimator's
  ``/diagnostics`` status, the reason in ``last_problem``, only finite estimates;
- a speed-sensor jump with the NIS divergence guard on: the status goes ERROR with a clear
  message and the estimates after the trip are the prior (σ = √P0);
- replay far faster than the estimator can follow with ``qos_depth`` 2: dropped messages are
  found as gaps in the stamps, counted (``gaps``, ``missing_samples``), the counts add up, and
  the estimates stay finite and bounded (the filter predicts across the gaps);
- the estimator SIGKILLed mid-replay: every detector status STALE within ``stale_timeout``;
  restarted, it recovers and the detector's levels come from the data again (equal to an
  offline run from the restart);
- the detector SIGKILLed and restarted mid-replay with the shipped thresholds: no alarm that
  the offline evaluation does not raise.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")

from fdi_ros.nodes.harness import Listener, NodeProcess, status_values, write_params_file  # noqa: E402
from fdi_ros.nodes.reference import bag_stamps, offline_statuses  # noqa: E402
from fdi_ros.paramfile import bag_path, config_path, load_params  # noqa: E402

pytestmark = pytest.mark.timeout(240)
STALE = b"\x03"
LABEL = {"actuator_current": "actuator current", "position_sensor": "position sensor"}


def _backend():
    try:
        from fdi_ros.models.actuator_jit import available
        return "numba" if available() else "numpy"
    except Exception:
        return "numpy"


def est_params(preset="ekf_nl_seed", **kw):
    d = load_params(config_path(preset), "estimator")
    d["backend"] = _backend()
    d.update(kw)
    return d


def latest(lis, prefix="estimator: filter"):
    st = lis.statuses(prefix)
    return status_values(st[-1][2]) if st else {}


def wait_up(lis, procs, n_diag=1, timeout=60):
    def up():
        for p in procs:
            if p.poll() is not None:
                raise AssertionError(p.output())
        return (lis.diag_sub.get_publisher_count() >= n_diag
                and latest(lis).get("estimate_subscribers", "0") >= "1")
    lis.wait_for(up, timeout, "estimator up and matched")


def replay(bag, tmp, rate, *extra):
    return NodeProcess("replay", ["-p", f"bag:={bag}", "-p", f"rate:={float(rate)}", "-p",
                                  "wait_for_subscribers:=1", "-p", "progress_period:=0.0", *extra],
                       log_dir=tmp, name=f"replay_{bag.name}")


# ----------------------------------------------------------------------------- bad input bag
def _bad_input_bag(path, T=0.01):
    from rosbags.rosbag2 import StoragePlugin, Writer

    from fdi_ros.bagio.actuator_bag import JOINT_STATES, JS_TYPE, SPEED_COMMAND, _typestore, joint_state
    ts = _typestore()
    nan, inf = math.nan, math.inf
    rng = np.random.default_rng(5)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cm = w.add_connection(JOINT_STATES, JS_TYPE, typestore=ts)
        cc = w.add_connection(SPEED_COMMAND, JS_TYPE, typestore=ts)
        clock = [0]

        def put(conn, msg, dt_ms=5):
            clock[0] += dt_ms * 1_000_000
            w.write(conn, clock[0], ts.serialize_cdr(msg, JS_TYPE))

        def ns(k):
            return int(round(k * T * 1e9))

        def meas(k, names=("motor", "servo"), pos=None, vel=None):
            pos = [nan, rng.normal(0, 0.002)] if pos is None else pos
            vel = [rng.normal(0, 0.3), nan] if vel is None else vel
            return joint_state(ts, ns(k), "actuator", names, pos, vel)

        def cmd(k):
            return joint_state(ts, ns(k), "actuator", ["motor"], [], [float(rng.normal(0, 5))])

        late = []
        for k in range(70):
            if k == 45:                          # late commands: 0.5 s of silence, then all
                put(cc, late[0], dt_ms=500)
                for c in late[1:]:
                    put(cc, c, dt_ms=0)
            if k == 5:
                m = meas(k, vel=[inf, nan])                                  # +inf
            elif k == 15:
                m = meas(k, pos=[nan, -inf])                                 # -inf
            elif k == 25:
                m = joint_state(ts, ns(k), "actuator", [], [], [])           # empty message
            elif k == 35:
                m = meas(k, names=("motor",), pos=[nan], vel=[0.1])          # missing name
            elif k == 50:
                m = meas(k, pos=[nan, 0.0, 1.0])                             # wrong length
            elif 10 <= k < 15:                                               # another order
                m = joint_state(ts, ns(k), "actuator", ["servo", "motor"],
                                [rng.normal(0, 0.002), nan], [nan, rng.normal(0, 0.3)])
            else:
                m = meas(k)
            put(cm, m)
            if 40 <= k < 45:
                late.append(cmd(k))
            else:
                put(cc, cmd(k))
            if k == 20:
                put(cm, meas(20))                                            # repeated stamp
            if k == 30:
                put(cm, meas(100_000_000))                                   # 10⁶ s ahead
        for k in range(10_000, 10_020):                                      # jumps 99.3 s ahead
            put(cm, meas(k))
            put(cc, cmd(k))


def test_bad_input_through_the_estimator_node(ros_env, tmp_path):
    bag = tmp_path / "bad_input"
    _bad_input_bag(bag)
    f = write_params_file(tmp_path / "p.yaml", {"estimator": est_params(diagnostics_period=0.05)})
    lis = Listener(estimate_topics=["fdi/estimate"])
    est = NodeProcess("estimator", ["--params-file", str(f)], log_dir=tmp_path)
    try:
        wait_up(lis, [est])
        rp = replay(bag, tmp_path, 1.0)
        assert rp.wait(60) == 0, rp.output()
        want = dict(measurements=92, processed=85, rejected=5, duplicates=1, out_of_order=0,
                    future_stamps=1, time_jump_resets=1, commands_held=5, no_command=0, gaps=0,
                    # the forward jump's skipped stamps (0.69 s -> 100 s at 10 ms) are counted
                    # as missing, so sent = received + missing holds across it (docs/PAIRING.md)
                    missing_samples=9930, missing_in_jumps=9930)

        def done():
            v = latest(lis)
            return v.get("processed") == "85" and v.get("pending") == "0"
        try:
            lis.wait_for(done, 30, "85 processed measurements")
        finally:
            v = latest(lis)
            print({k: v.get(k) for k in want}, v.get("last_problem"))
        assert {k: int(v[k]) for k in want} == want, est.output()
        sts = lis.statuses("estimator: filter")
        problems = {status_values(s)["last_problem"] for _, _, s in sts}
        warn_msgs = [s.message for _, _, s in sts if s.level == b"\x01"]
        text = " | ".join(problems) + est.output()
        for needle in ("velocity[motor] is inf", "position[servo] is -inf", "no 'motor' in name []",
                       "no 'servo' in name ['motor']", "position has 3 values for 2 names",
                       "max_gap", "time jumped ahead", "holding"):
            assert needle in text, (needle, text)
        assert any("rejected" in m for m in warn_msgs) and any("future stamps" in m for m in warn_msgs)
        msgs = [m for _, m in lis.estimates["fdi/estimate"]]
        assert len(msgs) == 85
        vals = [status_values(m.status[0]) for m in msgs]
        for v in vals:
            assert all(math.isfinite(float(v[k])) for k in v if k.endswith(".sigma") or k in ("f_a", "f_s"))
        assert [v["reset"] for v in vals].count("1") == 2            # start and the jump ahead
        assert {int(v["epoch_ns"]) for v in vals} == {0, 100_000_000_000}
        assert est.poll() is None
    finally:
        assert est.stop() == 0
        lis.close()


def _sensor_jump_bag(path, K=300, jump_at=150):
    from rosbags.rosbag2 import StoragePlugin, Writer

    from fdi_ros.bagio.actuator_bag import JOINT_STATES, JS_TYPE, SPEED_COMMAND, _typestore, joint_state
    from test_reliability_core import linear_data
    t, Y, U = linear_data(K, seed=4)
    Y = Y.copy()
    Y[jump_at:, 0] += 40.0
    ts = _typestore()
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cm = w.add_connection(JOINT_STATES, JS_TYPE, typestore=ts)
        cc = w.add_connection(SPEED_COMMAND, JS_TYPE, typestore=ts)
        for k in range(K):
            t_ns = int(round(t[k] * 1e9))
            m = joint_state(ts, t_ns, "actuator", ["motor", "servo"], [math.nan, Y[k, 1] * 0.978],
                            [Y[k, 0], math.nan])
            w.write(cm, t_ns, ts.serialize_cdr(m, JS_TYPE))
            c = joint_state(ts, t_ns, "actuator", ["motor"], [], [U[k]])
            w.write(cc, t_ns + 1, ts.serialize_cdr(c, JS_TYPE))


def test_divergence_guard_reports_error_and_resets(ros_env, tmp_path):
    bag = tmp_path / "sensor_jump"
    _sensor_jump_bag(bag)
    p = est_params("ekf_l", guard_nis=25.0, guard_window=20, diagnostics_period=0.05)
    f = write_params_file(tmp_path / "p.yaml", {"estimator": p})
    lis = Listener(estimate_topics=["fdi/estimate"])
    est = NodeProcess("estimator", ["--params-file", str(f)], log_dir=tmp_path)
    try:
        wait_up(lis, [est])
        rp = replay(bag, tmp_path, 2.0)
        assert rp.wait(60) == 0, rp.output()
        lis.wait_for(lambda: latest(lis).get("processed") == "300", 30, "300 processed")
        lis.wait_for(lambda: any(s.level == b"\x02" for _, _, s in lis.statuses("estimator: filter")),
                     10, "an ERROR status")
        err = [s for _, _, s in lis.statuses("estimator: filter") if s.level == b"\x02"]
        assert "filter diverged" in err[0].message and "guard" in err[0].message, err[0].message
        assert int(latest(lis)["guard_trips"]) >= 1
        assert "NIS divergence guard tripped" in latest(lis)["last_problem"]
        vals = [status_values(m.status[0]) for _, m in lis.estimates["fdi/estimate"]]
        tripped = [k for k, v in enumerate(vals) if v["guard_tripped"] == "1"]
        assert tripped and 150 <= tripped[0] < 150 + 25 and not any(
            v["guard_tripped"] == "1" for v in vals[:150]), tripped
        P0 = np.asarray(p["P0"], float)           # the diagonal
        for k in tripped:      # after a trip: the prior, not a confident wrong value
            assert float(vals[k]["f_a"]) == 0.0 and float(vals[k]["f_a.sigma"]) == pytest.approx(
                math.sqrt(P0[3]))
        print(f"guard tripped at samples {tripped}; status: {err[0].message}")
    finally:
        assert est.stop() == 0
        lis.close()


def test_qos_drops_are_counted_and_filter_predicts_across(ros_env, tmp_path):
    bag = bag_path("set4")
    f = write_params_file(tmp_path / "p.yaml", {"estimator": est_params(
        backend="numpy", max_gap=5.0, qos_depth=2, diagnostics_period=0.1, pairing_timeout=0.05)})
    lis = Listener(estimate_topics=["fdi/estimate"])
    est = NodeProcess("estimator", ["--params-file", str(f)], log_dir=tmp_path)
    try:
        wait_up(lis, [est])
        rp = replay(bag, tmp_path, 10.0)         # 1000 samples/s, ≈ 10 ms of compute each
        assert rp.wait(60) == 0, rp.output()
        last = bag_stamps(bag)[-1]

        def settled():       # the last sample in, nothing pending, 3 reports unchanged
            sts = [status_values(s) for _, _, s in lis.statuses("estimator: filter")][-3:]
            return len(sts) == 3 and all(v["pending"] == "0" and v["processed"] == sts[0]["processed"]
                                         and float(v["last_stamp"]) * 1e9 >= last - 5e7 for v in sts)
        lis.wait_for(settled, 60, "the estimator to settle")
        v = latest(lis)
        c = {k: int(v[k]) for k in ("measurements", "processed", "rejected", "gaps", "missing_samples",
                                     "commands_held", "no_command", "out_of_order", "duplicates",
                                     "future_stamps", "time_jump_resets")}
        msgs = [status_values(m.status[0]) for _, m in lis.estimates["fdi/estimate"]]
        first = min(int(m["epoch_ns"]) for m in msgs)
        span = int(round((float(v["last_stamp"]) * 1e9 - first) / 1e7)) + 1
        print(f"rate 10x, qos_depth 2: {c}, span {span} samples; compute {v['compute_ms_mean']} ms")
        assert c["gaps"] >= 1 and c["missing_samples"] >= 1, c      # drops happened and were seen
        assert c["future_stamps"] == c["time_jump_resets"] == 0, c   # all gaps < max_gap
        # every sample between the first and the last received is accounted for
        assert c["measurements"] + c["missing_samples"] == span, (c, span)
        assert c["processed"] + c["no_command"] + c["rejected"] == c["measurements"], c
        assert any(s.level == b"\x01" and "missing samples" in s.message
                   for _, _, s in lis.statuses("estimator: filter"))
        for m in msgs:      # predicted across the gaps: finite and bounded, no divergence
            assert math.isfinite(float(m["f_a"])) and 1e-3 < float(m["f_a.sigma"]) < 10.0
            assert math.isfinite(float(m["nis"]))
        # no bound on the NIS mean here: with a handful of samples received across multi-second
        # gaps spanning the unmodelled load steps, it depends on which samples arrived (CI dry
        # runs measured 72 and 1140); "not diverged" is the finite estimate with a bounded,
        # non-collapsed σ asserted above (a confident wrong filter would have σ → 0)
    finally:
        assert est.stop() == 0
        lis.close()


# ----------------------------------------------------------------------------- node faults
DETECTOR = {"hardware_id": "industrial_actuator", "stale_timeout": 1.0,
            "faults": ["actuator_current", "position_sensor"],
            "actuator_current.param": "f_a", "actuator_current.rule": "threshold",
            "actuator_current.C": 0.25,
            "position_sensor.param": "f_s", "position_sensor.rule": "threshold",
            "position_sensor.C": 0.5,
            # no start-up warm-up: the threshold rule is then truly stateless, so levels after a
            # restart do not depend on which estimate the detector happened to see first
            "actuator_current.warmup": 0.0, "position_sensor.warmup": 0.0}


def _det_levels(lis, since, prefix="detector: "):
    out = {}
    for _, st, s in lis.statuses(prefix, since=since, source="decisions"):
        if s.level != STALE:
            out.setdefault(st, {})[s.name[len(prefix):]] = (s.level[0], float(status_values(s)["estimate"]),
                                                            float(status_values(s)["sigma"]))
    return out


def test_estimator_killed_gives_stale_then_recovers(ros_env, tmp_path):
    bag = bag_path("set4")
    stamps = bag_stamps(bag)
    est_p = est_params()
    f = write_params_file(tmp_path / "p.yaml", {"estimator": dict(est_p, diagnostics_period=0.2),
                                                "detector": DETECTOR})
    lis = Listener(estimate_topics=["fdi/estimate"])
    procs = {n: NodeProcess(n, ["--params-file", str(f)], log_dir=tmp_path, name=n)
             for n in ("estimator", "detector")}
    try:
        wait_up(lis, procs.values(), n_diag=2)
        mark = len(lis.decisions)
        rp = replay(bag, tmp_path, 0.25)                    # 12 s of replay
        t_kill = stamps[0] + 600_000_000
        lis.wait_for(lambda: any(st >= t_kill for st in _det_levels(lis, mark)), 60, "0.6 s diagnosed")
        procs["estimator"].proc.kill()                      # SIGKILL: no goodbye
        procs["estimator"].proc.wait(10)
        t_dead = time.monotonic()
        last_est = lis.estimates["fdi/estimate"][-1][0]
        names = {f"detector: {lb}" for lb in LABEL.values()}

        def stale_all():
            got = {s.name: a for a, _, s in lis.statuses("detector: ", since=mark, source="decisions")
                   if s.level == STALE and a > last_est}
            return got if names <= set(got) else None
        got = lis.wait_for(stale_all, 5, "every fault STALE")
        delays = {n: a - last_est for n, a in got.items()}
        print(f"STALE after the last estimate: {delays} (stale_timeout 1.0 s)")
        assert all(0.95 <= d <= 1.0 + 0.4 for d in delays.values()), delays
        st = [s for _, _, s in lis.statuses("detector: ", since=mark, source="decisions") if s.level == STALE][-1]
        assert "no estimate received" in st.message
        # restart: the detector returns to levels computed from the data
        n_est = len(lis.estimates["fdi/estimate"])
        mark2 = len(lis.decisions)
        procs["estimator"] = NodeProcess("estimator", ["--params-file", str(f)], log_dir=tmp_path,
                                         name="estimator2")
        assert rp.wait(60) == 0, rp.output()
        lis.wait_for(lambda: stamps[-1] in _det_levels(lis, mark2), 60, "the last sample diagnosed")
        seq = _det_levels(lis, mark2)
        vals = [status_values(m.status[0]) for _, m in lis.estimates["fdi/estimate"][n_est:]]
        e0 = stamps.index({int(v["epoch_ns"]) for v in vals}.pop())
        first = min(seq)
        print(f"replay ended {time.monotonic() - t_dead:.2f} s after the kill; restarted filter from sample "
              f"{e0}, {len(seq)} samples diagnosed after it")
        assert len(seq) >= 100
        for start in range(e0, stamps.index(first) + 1):
            ref = dict(offline_statuses(bag, est_p, DETECTOR, start_index=start, epoch_index=e0))
            if all(seq[first][LABEL[fl]][1] == ref[first][fl][1] for fl in LABEL):
                break
        else:
            raise AssertionError("no offline start reproduces the restarted estimator")
        t_warm = first + int(0.1e9)   # the detector's warm-up after its new filter run
        for s, d in seq.items():      # levels (threshold rule: stateless) from the data again
            if s < t_warm:
                continue
            for fl, lb in LABEL.items():
                assert d[lb][0] == ref[s][fl][0], (s, lb, d[lb], ref[s][fl])
        assert any(d[LABEL["actuator_current"]][0] == 2 for d in seq.values())
        assert any(d[LABEL["actuator_current"]][0] == 0 for d in seq.values())
    finally:
        for p in procs.values():
            p.stop()
        lis.close()


def test_detector_restart_mid_replay_no_false_alarms(ros_env, tmp_path):
    bag = bag_path("set4")
    stamps = bag_stamps(bag)
    est_p = est_params("ekf_nl")
    det_p = load_params(config_path("detector_ekf_nl"), "detector")
    ref = dict(offline_statuses(bag, est_p, det_p))
    f = write_params_file(tmp_path / "p.yaml", {"estimator": dict(est_p, diagnostics_period=0.2),
                                                "detector": det_p})
    lis = Listener(estimate_topics=["fdi/estimate"])
    procs = {n: NodeProcess(n, ["--params-file", str(f)], log_dir=tmp_path, name=n)
             for n in ("estimator", "detector")}
    try:
        wait_up(lis, procs.values(), n_diag=2)
        mark = len(lis.decisions)
        rp = replay(bag, tmp_path, 0.5)
        t_kill = stamps[0] + 1_000_000_000
        lis.wait_for(lambda: any(st >= t_kill for st in _det_levels(lis, mark)), 60, "1 s diagnosed")
        procs["detector"].proc.kill()
        procs["detector"].proc.wait(10)
        mark2 = len(lis.decisions)
        procs["detector"] = NodeProcess("detector", ["--params-file", str(f)], log_dir=tmp_path,
                                        name="detector2")
        assert rp.wait(60) == 0, rp.output()
        lis.wait_for(lambda: stamps[-1] in _det_levels(lis, mark2), 60, "the last sample diagnosed")
        seq = _det_levels(lis, mark2)
        # how many samples remain after the restart depends on how fast the new process
        # starts (166 on a quiet machine, 32 at load 12-17); the fault window (2.7 s on) is
        # always among them, and the alarm there is asserted below
        assert len(seq) >= 20, len(seq)
        false = [(s, lb) for s, d in seq.items() for fl, lb in LABEL.items()
                 if d[lb][0] == 2 and ref[s][fl][0] != 2]
        alarms_ref = sorted((s - stamps[0]) / 1e9 for s in seq for fl in LABEL if ref[s][fl][0] == 2)
        alarms = sorted((s - stamps[0]) / 1e9 for s, d in seq.items() for lb in LABEL.values() if d[lb][0] == 2)
        print(f"detector restarted at {(min(seq) - stamps[0]) / 1e9:.2f} s; {len(seq)} samples after; "
              f"ERROR samples {len(alarms)} (offline {len(alarms_ref)}), false {len(false)}")
        assert not false, false[:5]
        for s, d in seq.items():        # the estimates are those of the uninterrupted filter
            for fl, lb in LABEL.items():
                assert d[lb][1:] == ref[s][fl][1:]
        if alarms_ref:                  # it still detects what the offline run detects
            assert alarms, "no alarm after the restart"
    finally:
        for p in procs.values():
            p.stop()
        lis.close()


# ----------------------------------------------------------------------------- node start-up
@pytest.mark.parametrize("node, change, needle", [
    ("estimator", {"R": [0.09, -1.0]}, "R: matrix must be positive definite"),
    ("estimator", {"P0": [1.0, 0.5] + [0.0] * 62}, "P0: matrix must be symmetric"),
    ("estimator", {"Q2": "big"}, "Q2"),
    ("estimator", {"max_gap": -1.0}, "max_gap"),
    ("detector", {"position_sensor.C": "high"}, "position_sensor.C"),
])
def test_node_bad_parameter_is_one_line(ros_env, tmp_path, node, change, needle):
    import os
    import subprocess
    import sys
    base = est_params() if node == "estimator" else dict(DETECTOR)
    base.update(change)
    f = write_params_file(tmp_path / "p.yaml", {node: base})
    r = subprocess.run([sys.executable, "-m", "fdi_ros.cli", node, "--ros-args", "--params-file", str(f)],
                       capture_output=True, text=True, timeout=60, env=dict(os.environ))
    out = r.stdout + r.stderr
    assert r.returncode == 2 and needle in out and "Traceback" not in out, out
    assert len([ln for ln in out.splitlines() if "error" in ln]) == 1, out
