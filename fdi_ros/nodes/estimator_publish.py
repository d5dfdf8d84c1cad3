"""How the estimator node publishes an estimate, and says why a measurement is malformed.

``publish_estimate``: the step's result as one ``fdi/estimate`` message (CDR bytes written
in Python with ``raw_cdr``, else rclpy's typed message), θ only without ``publish_states``;
in the composed pair the detector of the process gets the result first (intra-process
handoff, ``pair.py``) and the DDS copy's bytes are registered so it skips them.
"""
from __future__ import annotations

import dataclasses

from . import _common


def publish_estimate(node, stamp, r):
    from .adapters import ros_stamp
    p = node.p
    if not p["publish_states"]:          # θ only (the detector's input)
        nx = node.ekf.nx
        r = dataclasses.replace(r, names=r.names[nx:], z=r.z[nx:], sigma=r.sigma[nx:])
    sec, nsec, local = int(stamp.sec), int(stamp.nanosec), node.local
    if local is not None:                # the pair's detector: /diagnostics first
        local.on_local_result(sec, nsec, r, node.epoch_ns)
        node.n_handed += 1
    if p["raw_cdr"]:
        msg = _common.encode_estimate_cdr(sec, nsec, r, p["hardware_id"], epoch_ns=node.epoch_ns)
    else:
        msg = _common.encode_estimate(ros_stamp(stamp), r, p["hardware_id"], epoch_ns=node.epoch_ns)
    if local is not None:
        if not p["raw_cdr"]:             # the bytes, as the detector recognises its copy
            from rclpy.serialization import serialize_message
            msg = serialize_message(msg)
        local.copies.add(msg)            # its DDS copy, to be skipped
    node.pub.publish(msg)


def problem(adapter, msg) -> str:
    """Why a measurement message gives no usable values, in words."""
    if adapter.kind == "actuator":
        from ..bagio.actuator_bag import measurement_problem
        why = measurement_problem(msg)
        if why:
            return why
    return (f"NaN/inf or missing values (name {list(msg.name)}, {len(msg.position)} "
            f"positions, {len(msg.velocity)} velocities)")
