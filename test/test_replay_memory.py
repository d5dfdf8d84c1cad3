"""Memory regression checks (issue 5), deterministic and not timed: Python allocations
(``tracemalloc``) of repeated replay loops and of the estimator fed looped data in-process
must not grow after the first loop, and the replay's flow control waits once per
``max_unacked`` messages. The DDS-side growth this issue was about (a writer keeping the
memory of its largest unacknowledged backlog) is not visible to tracemalloc; it is measured
by ``fdi bench --only pipeline_memory`` (docs/PERFORMANCE.md)."""
from __future__ import annotations

import gc
import os
import sys
import tracemalloc
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

LOOPS = 6
#: allowed growth of traced Python memory over the last loops, measured from the end of a
#: loop already run under tracing (tracing starts after the first loops' imports and caches,
#: so that objects replaced later were traced when made). Measured: replay tens of bytes;
#: estimator: rclpy's publish keeps small objects (≈ 40 kB over the first five traced loops
#: of 500 samples, then levelling off; 6.7–41 kB in six loops, too noisy to bound), so its
#: check leaves allocations made inside rclpy out (then 2.4 kB measured in six loops)
MAX_GROWTH = 16 * 1024
WARM = 3     # estimator: traced loops before the baseline


def _traced(skip_rclpy=False):
    gc.collect()
    if not skip_rclpy:
        return tracemalloc.get_traced_memory()[0]
    # allocations with rclpy in their traceback (its publish keeps small objects, levelling
    # off after some tens of loops, not our state) left out
    snap = tracemalloc.take_snapshot().filter_traces(
        [tracemalloc.Filter(False, "*/rclpy/*", all_frames=True),
         tracemalloc.Filter(False, tracemalloc.__file__)])
    return sum(st.size for st in snap.statistics("filename"))


def test_replay_loops_do_not_grow_and_flow_control_waits(ros_env, monkeypatch):
    from fdi_ros.nodes import replay as rmod
    from fdi_ros.paramfile import bag_path

    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE", raising=False)
    prof = rmod._fastdds_profile()          # the replay's 20 ms heartbeat, as in main()
    bag = bag_path("set4")
    rclpy.init(args=["replay", "--ros-args", "-p", f"bag:={bag}", "-p", "rate:=1000.0",
                     "-p", "progress_period:=0.0", "-p", "max_unacked:=100",
                     "-p", "wait_for_subscribers:=1", "-p", "wait_timeout:=60.0"])
    rp = None
    try:
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        rp = rmod.Replay()
        # a reliable subscriber on both topics (never spun: DDS acknowledges on receipt)
        sink = Node("memory_sink")
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        subs = [sink.create_subscription(JointState, t, lambda m: None, qos)
                for t in ("actuator/joint_states", "actuator/speed_command")]
        assert subs
        assert rp.run() == 0                   # loop 1: imports, first publications
        per_loop = rp.total // 100
        assert rp.ack_waits == per_loop
        tracemalloc.start(10)
        try:
            assert rp.run() == 0               # under tracing, so objects it replaces are traced
            base = _traced()
            for _ in range(LOOPS - 2):
                assert rp.run() == 0
            growth = _traced() - base
        finally:
            tracemalloc.stop()
        assert rp.ack_waits == LOOPS * per_loop
        print(f"replay: {growth} B traced growth over loops 3..{LOOPS}")
        assert growth <= MAX_GROWTH, f"replay loops 3..{LOOPS} allocated {growth} B that stayed"
        sink.destroy_node()
    finally:
        if rp is not None:
            rp.destroy_node()
        rclpy.try_shutdown()
        if prof:
            os.unlink(prof)


def test_estimator_looped_data_does_not_grow(ros_env, tmp_path):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from pipeline_bench import _node_params, continuous_bag   # bench/ (not in the package)
    from fdi_ros.nodes.replay import _open_bag

    bag = tmp_path / "cont"                 # the memory benchmark's kind of bag, 5 s
    continuous_bag(bag, 5.0)
    r = _open_bag(bag)
    try:
        msgs = [(c.topic.endswith("speed_command"), deserialize_message(bytes(raw), JointState))
                for c, _, raw in r.messages()]
    finally:
        r.close()
    args = ["--ros-args", "--params-file", str(_node_params(str(tmp_path)))]
    rclpy.init(args=["estimator"] + args)
    node = None
    try:
        from fdi_ros.nodes.estimator import _node_class
        node = _node_class()(args)

        def loop():
            for is_cmd, m in msgs:
                (node.on_command if is_cmd else node.on_measurement)(m)
            node.on_pairing_timer()
            node.publish_status()
        loop()
        loop()                                 # loop 2: the first jump back and filter reset
        tracemalloc.start(10)
        try:
            for _ in range(WARM):              # under tracing, so objects they replace are traced
                loop()
            base = _traced(skip_rclpy=True)
            for _ in range(LOOPS):
                loop()
            growth = _traced(skip_rclpy=True) - base
        finally:
            tracemalloc.stop()
        n = sum(1 for is_cmd, _ in msgs if not is_cmd)
        loops = 2 + WARM + LOOPS
        assert node.counts["processed"] == loops * n
        assert node.counts["time_jump_resets"] == loops - 1
        print(f"estimator: {growth} B traced growth over {LOOPS} loops after {2 + WARM}")
        assert growth <= MAX_GROWTH, f"estimator: {LOOPS} loops after {2 + WARM} allocated {growth} B that stayed"
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
