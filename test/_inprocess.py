"""In-process estimator node for the pairing tests: built as the node process builds it, with
its publisher replaced by a recorder, so a test calls its callbacks directly in any order
and compares what it would have published with the offline core (no DDS, no timing)."""
from __future__ import annotations

import contextlib


@contextlib.contextmanager
def estimator_node(preset: str):
    """The estimator node of ``preset`` in its own rclpy context (diagnostics timer idle)."""
    import rclpy

    import fdi_ros.nodes.estimator as est

    args = ["--ros-args", "-p", f"preset:={preset}", "-p", "diagnostics_period:=100.0"]
    rclpy.init(args=["estimator"] + args)
    n = None
    try:
        n = est._node_class()(args)
        yield n
    finally:
        if n is not None:
            n.destroy_node()
        rclpy.try_shutdown()


class RecordingPub:
    """Stands in for the node's estimate publisher: keeps what is published, no subscriber."""

    def __init__(self):
        self.got = []

    def publish(self, r):
        self.got.append(r)

    def get_subscription_count(self):
        return 0
