"""An offline run (``fdi eval --mcap OUT.mcap``) as an MCAP file that Foxglove opens.

Written with the ``mcap`` package's writer in the ``ros2`` profile: ``ros2msg`` schemas
(the message definitions rosbags generates) and CDR messages (rosbags' serialiser), stamped
with the bag's own times, so the file lines up with the input bag in Foxglove or PlotJuggler.
Topics, one message per sample:

- ``/fdi/estimate`` — ``sensor_msgs/msg/JointState``: ``name`` = the filter's estimates
  (states, then θ such as f_a, f_s), ``position`` = their means, ``velocity`` = their σ
  (plot ``/fdi/estimate.position[6]`` for f_a of the soft model), ``effort`` = [NIS];
- ``/diagnostics`` — ``diagnostic_msgs/msg/DiagnosticArray``: one status per fault named
  ``"detector: <label>"`` with the level of that sample (OK/WARN/ERROR), ``hardware_id`` and
  numeric KeyValues ``level``, ``estimate``, ``sigma``, ``statistic``, ``threshold``,
  ``active`` (what the detector node publishes per sample on ``fdi/status``).

Rejected samples (NaN, wrong size, time not increasing) have no estimate and no message.
"""
from __future__ import annotations

import math

import numpy as np

LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


def write_run_mcap(path, rr, data, rules, hardware_id: str = "industrial_actuator") -> int:
    """Write the run ``rr`` (:func:`fdi_ros.evaluation.runner.run` on ``data``) to ``path``;
    returns the number of messages written. Raises OSError when the file cannot be written."""
    from mcap.writer import CompressionType, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    JointState = T["sensor_msgs/msg/JointState"]
    DiagnosticArray = T["diagnostic_msgs/msg/DiagnosticArray"]
    DiagnosticStatus = T["diagnostic_msgs/msg/DiagnosticStatus"]
    KeyValue = T["diagnostic_msgs/msg/KeyValue"]
    labels = {r.fault: getattr(r, "label", r.fault) or r.fault for r in rules}
    names = list(rr.names)
    idx = {f: names.index(p) if p in names else None for f, p in rr.params.items()}

    def num(x) -> str:
        return repr(float(x)) if math.isfinite(float(x)) else "nan"

    n = 0
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD if _has_zstd() else CompressionType.NONE)
        w.start(profile="ros2", library="fdi_ros")
        ch = {}
        for topic, msgtype in (("/fdi/estimate", "sensor_msgs/msg/JointState"),
                               ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")):
            msgdef, _ = ts.generate_msgdef(msgtype, ros_version=2)
            sid = w.register_schema(name=msgtype, encoding="ros2msg", data=msgdef.encode())
            ch[topic] = (w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid), msgtype)
        seq = 0
        for k in range(len(rr.t)):
            if rr.rejected[k] or not np.all(np.isfinite(rr.z[k])):
                continue
            t_ns = int(data.t0_ns) + int(round(float(rr.t[k]) * 1e9))
            stamp = Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
            est = JointState(header=Header(stamp=stamp, frame_id=""), name=names,
                             position=np.asarray(rr.z[k], float), velocity=np.asarray(rr.sigma[k], float),
                             effort=np.array([float(rr.nis[k])]))
            statuses = []
            for f in rr.active:
                lv = int(rr.level[f][k])
                i = idx.get(f)
                mean = rr.z[k][i] if i is not None else math.nan
                sig = rr.sigma[k][i] if i is not None else math.nan
                kv = [KeyValue(key=a, value=b) for a, b in (
                    ("level", str(lv)), ("estimate", num(mean)), ("sigma", num(sig)),
                    ("statistic", num(rr.stat[f][k])), ("threshold", num(rr.threshold[f][k])),
                    ("active", "1" if rr.active[f][k] else "0"), ("param", rr.params[f]))]
                statuses.append(DiagnosticStatus(
                    level=lv, name=f"detector: {labels.get(f, f)}", hardware_id=hardware_id,
                    message=LEVEL_NAMES.get(lv, str(lv)) + (" (alarm)" if rr.active[f][k] else ""),
                    values=kv))
            diag = DiagnosticArray(header=Header(stamp=stamp, frame_id=""), status=statuses)
            for topic, msg in (("/fdi/estimate", est), ("/diagnostics", diag)):
                cid, msgtype = ch[topic]
                w.add_message(channel_id=cid, log_time=t_ns, publish_time=t_ns, sequence=seq,
                              data=bytes(ts.serialize_cdr(msg, msgtype)))
                seq += 1
                n += 1
        w.finish()
    return n


def _has_zstd() -> bool:
    try:
        import zstandard  # noqa: F401
        return True
    except ImportError:
        return False
