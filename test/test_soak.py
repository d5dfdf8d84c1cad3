"""Soak test (issue 6, outside the default suite): one hour of bag time through replay →
estimator → detector at a high replay rate.

Run: ``FDI_SOAK=1 .venv/bin/python -m pytest -s -m soak test/test_soak.py`` (optional:
``FDI_SOAK_SECONDS`` bag seconds, default 3600; ``FDI_SOAK_RATE`` replay rate, default 5;
``FDI_SOAK_QOS_DEPTH`` reliable queue depth of all nodes, default 20000, so that CPU stalls of
a shared machine are absorbed instead of dropping samples — with the default 1000 at 8x a
loaded 2-core machine dropped samples, which the estimator counted as gaps).

The bag is the shipped sets 1–4 and their fault-free twins concatenated end to end with
continuous stamps (10 ms apart) until the duration is reached. Asserts: no node crashes, every
measurement processed (no drop, gap or rejection), the estimator's and detector's resident
memory does not grow (RSS sampled from ``/proc`` during the run: the last sample within 25 MB
of the one at a quarter of the run), and the detector's level of both faults at every one of
the 360 000 stamps identical to the offline evaluation (``fdi_ros.evaluation.runner.run`` via
``reference.offline_statuses``). The listener keeps only (stamp, levels) per message.
"""
from __future__ import annotations

import os
import time

import pytest

pytest.importorskip("rclpy")

from fdi_ros.nodes.harness import Listener, NodeProcess, status_values, write_params_file  # noqa: E402
from fdi_ros.paramfile import bag_path, config_path, load_params  # noqa: E402

pytestmark = [pytest.mark.soak,
              pytest.mark.skipif(os.environ.get("FDI_SOAK") != "1", reason="soak test: set FDI_SOAK=1"),
              pytest.mark.timeout(4 * 3600)]

SETS = ["set1", "set2", "set3", "set4", "set1_nofault", "set2_nofault", "set3_nofault", "set4_nofault"]


def long_bag(path, seconds: float):
    """Concatenate the shipped bags (3 s each) with continuous stamps → ``seconds`` of data."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from fdi_ros.bagio.actuator_bag import (JOINT_STATES, JS_TYPE, SPEED_COMMAND, _typestore,
                                            joint_state, read_actuator_bag)
    ts = _typestore()
    segs = [read_actuator_bag(bag_path(s)) for s in SETS]
    n_total = int(round(seconds / 0.01))
    nan = float("nan")
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cm = w.add_connection(JOINT_STATES, JS_TYPE, typestore=ts)
        cc = w.add_connection(SPEED_COMMAND, JS_TYPE, typestore=ts)
        k = 0
        while k < n_total:
            for d in segs:
                for i in range(len(d.t)):
                    if k >= n_total:
                        break
                    t_ns = k * 10_000_000
                    m = joint_state(ts, t_ns, "actuator", ["motor", "servo"], [nan, d.s_m[i]], [d.n_m[i], nan])
                    w.write(cm, t_ns, ts.serialize_cdr(m, JS_TYPE))
                    c = joint_state(ts, t_ns, "actuator", ["motor"], [], [d.n_ref[i]])
                    w.write(cc, t_ns, ts.serialize_cdr(c, JS_TYPE))
                    k += 1
    return n_total


class CompactListener(Listener):
    """Keeps the estimator's latest /diagnostics status and (stamp, {status name: level}) per
    decision message (fdi/status), not the messages."""

    def _add(self, lst, msg):
        from fdi_ros.nodes._common import stamp_ns
        with self.cond:
            if lst is self.diagnostics:
                st = msg.status
                if st and st[0].name.startswith("estimator: filter"):
                    self.est_status = status_values(st[0])
                    self.est_level = st[0].level[0]
                    self.est_levels.append(st[0].level[0])
            elif lst is self.decisions:
                lst.append((stamp_ns(msg.header.stamp), {s.name: s.level[0] for s in msg.status}))
            self.cond.notify_all()


def rss_mb(pid) -> float:
    with open(f"/proc/{pid}/status") as f:
        for ln in f:
            if ln.startswith("VmRSS:"):
                return int(ln.split()[1]) / 1024
    return float("nan")


def test_soak_one_hour_of_bag_time(ros_env, tmp_path):
    from fdi_ros.nodes.reference import offline_statuses

    seconds = float(os.environ.get("FDI_SOAK_SECONDS", "3600"))
    rate = float(os.environ.get("FDI_SOAK_RATE", "5"))
    t0 = time.monotonic()
    bag = tmp_path / "long"
    n = long_bag(bag, seconds)
    t_bag = time.monotonic() - t0
    est = load_params(config_path("ekf_nl"), "estimator")
    try:
        from fdi_ros.models.actuator_jit import available
        est["backend"] = "numba" if available() else "numpy"
    except Exception:
        est["backend"] = "numpy"
    det = load_params(config_path("detector_ekf_nl"), "detector")
    t1 = time.monotonic()
    ref = offline_statuses(bag, est, det)
    t_ref = time.monotonic() - t1
    assert len(ref) == n
    # deep reliable queues: a CPU stall of the shared machine (seconds) must not drop samples
    depth = int(os.environ.get("FDI_SOAK_QOS_DEPTH", "20000"))
    f = write_params_file(tmp_path / "p.yaml", {"estimator": dict(est, diagnostics_period=1.0, qos_depth=depth),
                                                "detector": dict(det, qos_depth=depth)})
    lis = CompactListener(depth=100000)
    lis.est_status, lis.est_level, lis.est_levels = {}, 0, []
    procs = {k: NodeProcess(k, ["--params-file", str(f)], log_dir=tmp_path, name=k)
             for k in ("estimator", "detector")}
    rss = {k: [] for k in procs}
    try:
        lis.wait_for(lambda: lis.est_status.get("estimate_subscribers", "0") >= "1"
                     and lis.diag_sub.get_publisher_count() >= 2, 60, "nodes up")
        t2 = time.monotonic()
        rp = NodeProcess("replay", ["-p", f"bag:={bag}", "-p", f"rate:={rate}", "-p",
                                    "wait_for_subscribers:=1", "-p", "progress_period:=60.0",
                                    "-p", f"qos_depth:={depth}"],
                         log_dir=tmp_path, name="replay")
        last = [0.0]
        last_stamp = (n - 1) * 10_000_000

        def done():
            now = time.monotonic()
            if now - last[0] >= 10.0:
                last[0] = now
                for k, p in procs.items():
                    assert p.poll() is None, f"{k} died:\n{p.output()[-3000:]}"
                    rss[k].append((now - t2, rss_mb(p.proc.pid)))
            return lis.decisions and lis.decisions[-1][0] == last_stamp
        lis.wait_for(done, seconds / rate * 3 + 120, "the last sample diagnosed")
        wall = time.monotonic() - t2
        assert rp.wait(120) == 0, rp.output()[-3000:]
        lis.wait_for(lambda: lis.est_status.get("pending") == "0" and
                     float(lis.est_status.get("last_stamp", "nan")) * 1e9 >= last_stamp - 1e6,
                     30, "final estimator status")
        v = lis.est_status
        with lis.cond:
            got = list(lis.decisions)
        levels = {}
        for st, d in got:
            if 3 in d.values():
                continue
            levels[st] = d
        labels = {"actuator_current": "detector: actuator current", "position_sensor": "detector: position sensor"}
        diff = [st for st, d in ref if levels.get(st) is None or
                any(levels[st][labels[fl]] != lv for fl, (lv, _, _) in d.items())]
        n_err = {fl: sum(1 for _, d in ref if d[fl][0] == 2) for fl in labels}
        growth = {k: round(r[-1][1] - r[len(r) // 4][1], 1) for k, r in rss.items() if len(r) >= 4}
        summary = (f"soak: {seconds:g} s of bag time ({n} samples, bag written in {t_bag:.0f} s, offline "
                   f"reference {t_ref:.0f} s) at {rate:g}x in {wall:.0f} s wall "
                   f"({n / wall:.0f} samples/s); estimator processed {v.get('processed')}, "
                   f"rejected {v.get('rejected')}, gaps {v.get('gaps')} ({v.get('missing_samples')} missing), "
                   f"held {v.get('commands_held')}, resets {v.get('time_jump_resets')}, "
                   f"compute {float(v.get('compute_ms_mean', 'nan')):.3f} ms mean / "
                   f"{float(v.get('compute_ms_max', 'nan')):.1f} ms max; detector levels differing from "
                   f"offline: {len(diff)} of {n}; offline ERROR samples {n_err}; RSS MB "
                   + ", ".join(f"{k} {r[0][1]:.0f} -> {r[len(r) // 4][1]:.0f} -> {r[-1][1]:.0f}"
                               for k, r in rss.items() if r)
                   + f"; growth after the first quarter {growth}")
        print(summary)
        (tmp_path.parent / "soak_summary.txt").write_text(summary + "\n")
        assert v.get("processed") == str(n) and v.get("gaps") == "0" and v.get("rejected") == "0"
        assert not diff, diff[:5]
        assert all(g < 25.0 for g in growth.values()), growth
    finally:
        for p in procs.values():
            p.stop()
        lis.close()
