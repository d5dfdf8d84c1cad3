"""The ``replay`` node: publish a rosbag2 (MCAP or sqlite3) at its recorded times.

Each message is published unchanged (its raw CDR bytes, so header stamps are the bag's) at
``start + (t_bag − t_first)/rate`` on a steady clock, on the topic name made relative (the
leading ``/`` stripped) so ``-r __ns:=/left_arm`` moves everything into a namespace.
Optional ``/clock`` (``rosgraph_msgs/Clock``) from bag time drives ``use_sim_time`` nodes.
Parameters: ``bag``, ``rate``, ``start_offset``, ``loop``, ``topics``, ``publish_clock``,
``qos_depth``, ``wait_for_subscribers``/``wait_topics``/``wait_timeout`` (hold the first
message until the consumers are matched; with ``wait_for_pipeline`` also until an estimator
of the namespace reports a consumer of its estimates, so nothing is lost downstream), ``progress_period``, ``max_unacked``/``ack_timeout``
(flow control, below). Exits 0 at the end of the bag (unless looping); a missing/corrupt bag
or an unpublishable type is a one-line error and exit code 2.

Flow control (``max_unacked`` > 0, off by default): after every ``max_unacked`` messages the
replay waits until its reliable subscribers have acknowledged everything published (at most
``ack_timeout`` seconds per publisher, then it carries on), and a wait that made it late
shifts the schedule instead of a catch-up burst. Without it a replay faster than its
consumers leaves up to ``qos_depth`` unacknowledged samples per topic in its DDS writer, and
the memory of that backlog stays allocated after it drains (measured ≈ 2.7 kB per
JointState sample: a 15 s stall of the estimator at 2,000 messages/s cost the replay +81 MB
of RSS for good; with ``max_unacked:=500`` +0.5 MB, docs/PERFORMANCE.md). The replay's
writers use a 20 ms heartbeat (a Fast DDS profile written at start unless
``FASTRTPS_DEFAULT_PROFILES_FILE`` is set) so that acknowledgements come within
milliseconds, not Fast DDS's default 3 s.

Pacing on a consumer's output (``pace_topic``, off by default; ``pace_type`` its message
type, default ``diagnostic_msgs/msg/DiagnosticArray``, whose first field is a header): the
acknowledgements above only say a sample reached the subscriber's queue, not that it was
processed, so a slow estimator still queues (and drops, at keep-last ``qos_depth``) what it
cannot process. With ``pace_topic:=fdi/estimate`` the replay takes that topic's raw messages
(no executor; the header stamp from the CDR) and, checking every 20th message, holds while
the latest stamp is more than ``max_ahead`` seconds of bag time (default 1.0) behind the
message it is about to publish (at most ``ack_timeout`` per hold); at the end of each loop it
waits until the consumer is within ``max_ahead`` of the loop's last stamp before jumping back. Measured: 7.9× achieved for 10×
at load 4.2 (a paced replay follows its slowest consumer).
"""
from __future__ import annotations

import importlib
import math
import sys
import time
from pathlib import Path

from ._common import SCHED_PARAMS, StartupError, apply_sched, check_sched_params, declare, run_node

PROG = "replay"


def _msg_class(msgtype: str):
    """``sensor_msgs/msg/JointState`` → the rclpy message class, or None."""
    parts = msgtype.split("/")
    if len(parts) != 3:
        return None
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError):
        return None


def _open_bag(path: Path):
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise StartupError("the Python package 'rosbags' is not installed; replay reads bags "
                           "with it (pip install rosbags)") from None

    if not str(path):
        raise StartupError("parameter 'bag' is empty: give a bag directory or file, "
                           "e.g. -p bag:=bags/set4")
    if not path.exists():
        raise StartupError(f"bag {path} does not exist")
    try:
        reader = AnyReader([path])
        reader.open()
    except Exception as e:  # rosbags raises many unrelated types for corrupt input
        raise StartupError(f"cannot open bag {path}: {' '.join(str(e).split()) or type(e).__name__}") from None
    return reader


def _storage_counts(path: Path):
    """Messages per topic as the bag's storage files hold them (MCAP: its summary or a scan
    with the ``mcap`` reader; sqlite3: a query), independent of ``metadata.yaml``; None when
    they cannot be read this way (compressed, another storage, a file without metadata)."""
    import yaml

    meta = path / "metadata.yaml"
    if not path.is_dir() or not meta.exists():
        return None
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        if info.get("compression_mode") or info.get("compression_format"):
            return None
        files = [path / Path(f).name for f in info["relative_file_paths"]]
        storage = info["storage_identifier"]
    except Exception:
        return None
    counts: dict = {}
    try:
        for f in files:
            if storage == "mcap":
                from mcap.reader import make_reader

                with open(f, "rb") as fh:
                    reader = make_reader(fh)
                    summary = reader.get_summary()
                    if summary is not None and summary.statistics is not None:
                        for cid, n in summary.statistics.channel_message_counts.items():
                            t = summary.channels[cid].topic
                            counts[t] = counts.get(t, 0) + n
                    else:
                        for _schema, channel, _msg in reader.iter_messages():
                            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            elif storage == "sqlite3":
                import sqlite3

                con = sqlite3.connect(f"file:{f}?mode=ro", uri=True)
                try:
                    for t, n in con.execute("SELECT topics.name, COUNT(messages.id) FROM topics "
                                            "LEFT JOIN messages ON messages.topic_id = topics.id "
                                            "GROUP BY topics.name"):
                        counts[t] = counts.get(t, 0) + int(n)
                finally:
                    con.close()
            else:
                return None
    except ImportError:
        return None
    except Exception as e:
        raise StartupError(f"bag {path}: cannot read its storage file(s): "
                           f"{' '.join(str(e).split()) or type(e).__name__}") from None
    return counts


def check_bag_contents(path: Path, reader) -> None:
    """Refuse a bag whose ``metadata.yaml`` does not describe its storage: a topic listed with
    another message count, a topic in the storage that the metadata omits or renames (rosbags
    reads only the topics the metadata lists, so its messages would silently not be
    replayed), or a listed topic with no messages there. Without storage counts (see
    :func:`_storage_counts`) the messages rosbags yields are counted instead."""
    listed: dict = {}
    for c in reader.connections:
        listed[c.topic] = listed.get(c.topic, 0) + int(c.msgcount)
    stored = _storage_counts(path)
    if stored is None:
        stored = {}
        try:
            for c, _t, _raw in reader.messages():
                stored[c.topic] = stored.get(c.topic, 0) + 1
        except Exception as e:
            raise StartupError(f"bag {path} is corrupt or truncated: "
                               f"{' '.join(str(e).split()) or type(e).__name__}") from None
    bad = [f"{t}: metadata {listed.get(t, 'does not list it')}, storage {stored.get(t, 0)}"
           for t in sorted(set(listed) | set(stored)) if listed.get(t) != stored.get(t, 0)
           and not (t not in listed and stored.get(t, 0) == 0)]
    if bad:
        raise StartupError(f"bag {path}: metadata.yaml does not match the storage "
                           f"(message counts {'; '.join(bad)}); re-index the bag "
                           f"(ros2 bag reindex) or fix metadata.yaml")


class Replay:
    def __init__(self):
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy

        self.node = node = Node("replay")
        bag = str(declare(node, "bag", ""))
        self.rate = declare(node, "rate", 1.0)
        self.start_offset = declare(node, "start_offset", 0.0)
        self.loop = declare(node, "loop", False)
        topics = declare(node, "topics", [""])
        self.publish_clock = declare(node, "publish_clock", False)
        depth = declare(node, "qos_depth", 1000)
        self.wait_n = declare(node, "wait_for_subscribers", 0)
        wait_topics = declare(node, "wait_topics", ["actuator/joint_states", "actuator/speed_command"])
        self.wait_pipeline = declare(node, "wait_for_pipeline", False)
        self.wait_timeout = declare(node, "wait_timeout", 30.0)
        self.progress_period = declare(node, "progress_period", 1.0)
        self.max_unacked = declare(node, "max_unacked", 0)
        self.ack_timeout = declare(node, "ack_timeout", 5.0)
        pace_topic = str(declare(node, "pace_topic", ""))
        pace_type = str(declare(node, "pace_type", "diagnostic_msgs/msg/DiagnosticArray"))
        self.max_ahead = declare(node, "max_ahead", 1.0)
        self.sched_p = {k: declare(node, k, SCHED_PARAMS[k]) for k in ("sched_priority", "cpu_affinity")}
        self._check_params(depth)
        check_sched_params(self.sched_p)
        if isinstance(topics, str):
            topics = [topics]
        self.topics = {t.lstrip("/") for t in (topics or []) if t}

        try:
            bag = str(Path(bag))  # bag names of shipped sets ('set4') resolve too
            if bag and not Path(bag).exists():
                from ..paramfile import bag_path
                try:
                    bag = str(bag_path(bag))
                except FileNotFoundError:
                    pass
        except Exception:
            pass
        self.bag = Path(bag)
        self.reader = _open_bag(self.bag)
        try:
            check_bag_contents(self.bag, self.reader)
        except StartupError:
            self.reader.close()
            raise
        qos = QoSProfile(depth=int(depth), reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self.conns = []
        self.pubs = {}
        unknown_filter = set(self.topics)
        for c in self.reader.connections:
            rel = c.topic.lstrip("/")
            unknown_filter.discard(rel)
            if self.topics and rel not in self.topics:
                continue
            cls = _msg_class(c.msgtype)
            if cls is None:
                self.reader.close()
                raise StartupError(f"bag {self.bag}: topic {c.topic} has type {c.msgtype}, which this "
                                   f"ROS installation cannot publish (exclude it with -p topics:=[...])")
            self.conns.append(c)
            if rel not in self.pubs:
                self.pubs[rel] = node.create_publisher(cls, rel, qos)
        if unknown_filter:
            node.get_logger().warning(f"topics not in the bag: {sorted(unknown_filter)}")
        if not self.conns:
            self.reader.close()
            raise StartupError(f"bag {self.bag}: no topics to replay (filter {sorted(self.topics)})")
        self.clock_pub = None
        if self.publish_clock:
            from rosgraph_msgs.msg import Clock
            self.clock_pub = node.create_publisher(Clock, "/clock", QoSProfile(depth=10))
        self.wait_topics = [t.lstrip("/") for t in wait_topics if t and t.lstrip("/") in self.pubs]
        self.total = sum(c.msgcount for c in self.conns)
        self.ack_waits = self.ack_timeouts = 0
        self.ack_wait_s = self.ack_wait_max = 0.0
        # pacing on a consumer's output (pace_topic): its latest header stamp, raw CDR taken
        # without an executor
        self.pace_sub = None
        self.pace_ns = None
        self.pace_holds = self.pace_timeouts = 0
        self.pace_hold_s = 0.0
        if pace_topic:
            cls = _msg_class(pace_type)
            if cls is None:
                self.reader.close()
                raise StartupError(f"parameter 'pace_type': unknown message type {pace_type!r}")
            self.pace_sub = node.create_subscription(cls, pace_topic, lambda m: None, qos, raw=True)
        self.sched = apply_sched(self.sched_p["sched_priority"], self.sched_p["cpu_affinity"],
                                 node.get_logger())

    def _check_params(self, depth):
        def num(name, v, lo, strict=True):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or (v <= lo if strict else v < lo):
                raise StartupError(f"parameter '{name}': must be a number {'>' if strict else '>='} {lo}, got {v!r}")
            return float(v)
        self.rate = num("rate", self.rate, 0.0)
        self.start_offset = num("start_offset", self.start_offset, 0.0, strict=False)
        self.wait_timeout = num("wait_timeout", self.wait_timeout, 0.0)
        self.progress_period = num("progress_period", self.progress_period, 0.0, strict=False)
        self.ack_timeout = num("ack_timeout", self.ack_timeout, 0.0)
        self.max_ahead = num("max_ahead", self.max_ahead, 0.0)
        for name, v in (("loop", self.loop), ("publish_clock", self.publish_clock)):
            if not isinstance(v, bool):
                raise StartupError(f"parameter '{name}': must be true or false, got {v!r}")
        for name, v in (("qos_depth", depth), ("wait_for_subscribers", self.wait_n),
                        ("max_unacked", self.max_unacked)):
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "qos_depth" else 0):
                raise StartupError(f"parameter '{name}': must be an integer >= "
                                   f"{1 if name == 'qos_depth' else 0}, got {v!r}")

    # ------------------------------------------------------------------ running
    def destroy_node(self):
        try:
            self.reader.close()
        finally:
            self.node.destroy_node()

    def _ok(self) -> bool:
        return self.node.context.ok()

    def _sleep_until(self, target: float) -> bool:
        while True:
            now = time.monotonic()
            if now >= target:
                return True
            if not self._ok():
                return False
            time.sleep(min(target - now, 0.05))

    def _wait_for_subscribers(self) -> bool:
        if not self._wait_for_own_subscribers():
            return False
        return self._wait_for_pipeline() if self.wait_pipeline else True

    def _wait_for_pipeline(self) -> bool:
        """``wait_for_pipeline``: hold the first message until an estimator of this namespace
        reports, on ``/diagnostics``, that the pipeline around it is matched both ways:
        a consumer of its estimates (``estimate_subscribers`` >= 1 in its filter status, or
        the composed pair's in-process handoff), and, in its input status, a matched
        publisher on each of its inputs that this replay publishes (``<topic>.publishers``).
        Matching is per side: this replay seeing the estimator's subscriptions does not mean
        the estimator's readers have matched this replay's writers, and a first sample sent
        before they have arrives only with the writer's next heartbeat. Raw CDR taken from a
        subscription without an executor, as the pacing does; the estimator reports once per
        ``diagnostics_period``."""
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile
        from rclpy.serialization import deserialize_message

        ns = self.node.get_namespace().strip("/")
        prefix = f"{ns}/" if ns else ""
        mine = [t.strip("/") for t in self.pubs]
        sub = self.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: None,
                                            QoSProfile(depth=100), raw=True)
        log = self.node.get_logger()
        log.info("waiting until an estimator reports a consumer of its estimates and its inputs matched")
        deadline = time.monotonic() + self.wait_timeout
        seen, consumer, inputs = {}, set(), {}
        try:
            while self._ok():
                while True:
                    try:
                        with sub.handle:
                            info = sub.handle.take_message(sub.msg_type, True)
                    except Exception:
                        info = None
                    if info is None:
                        break
                    for st in deserialize_message(info[0], DiagnosticArray).status:
                        name = st.name.lstrip("/")
                        if ns and not name.startswith(prefix):
                            continue
                        if not ns and "/" in name.split(":")[0]:
                            continue
                        node = name.split(":")[0]
                        vals = {kv.key: kv.value for kv in st.values}
                        if "estimate_subscribers" in vals:
                            n = vals.get("estimate_subscribers", "0")
                            seen[name] = n
                            if (n.isdigit() and int(n) >= 1) or vals.get("intra_process", "").startswith("on"):
                                consumer.add(node)
                        counts = {k[:-len(".publishers")].strip("/"): v for k, v in vals.items()
                                  if k.endswith(".publishers")}
                        if counts:
                            inputs[node] = all(v.isdigit() and int(v) >= 1 for t, v in counts.items()
                                               if any(t == m or t.endswith("/" + m) for m in mine))
                            seen[name] = {t: counts[t] for t in counts}
                    if any(inputs.get(n, False) for n in consumer):
                        return True
                if time.monotonic() > deadline:
                    print(f"{PROG}: error: timed out after {self.wait_timeout:g} s waiting for an "
                          f"estimator to report a consumer of its estimates and its inputs matched "
                          f"({'reports seen: ' + str(seen) if seen else 'no estimator status seen on /diagnostics'})",
                          file=sys.stderr)
                    return False
                time.sleep(0.02)
            return False
        finally:
            self.node.destroy_subscription(sub)

    def _wait_for_own_subscribers(self) -> bool:
        if self.wait_n <= 0 or not self.wait_topics:
            return True
        log = self.node.get_logger()
        log.info(f"waiting for {self.wait_n} subscriber(s) on {self.wait_topics}")
        deadline = time.monotonic() + self.wait_timeout
        while self._ok():
            counts = {t: self.pubs[t].get_subscription_count() for t in self.wait_topics}
            if all(n >= self.wait_n for n in counts.values()):
                return True
            if time.monotonic() > deadline:
                print(f"{PROG}: error: timed out after {self.wait_timeout:g} s waiting for "
                      f"{self.wait_n} subscriber(s); matched: {counts}", file=sys.stderr)
                return False
            time.sleep(0.01)
        return False

    def _wait_acked(self) -> bool:
        """``max_unacked``: wait until every reliable subscriber has acknowledged all that was
        published (at most ``ack_timeout`` per publisher). Bounds the samples each publisher
        holds for slow subscribers, hence its memory (DDS keeps an unacknowledged sample,
        up to ``qos_depth`` of them, and the memory of that backlog stays allocated after
        it drains). False when shutting down."""
        from rclpy.duration import Duration

        t0 = time.monotonic()
        for p in self.pubs.values():
            if not self._ok():
                return False
            if p.get_subscription_count() == 0:
                continue
            if not p.wait_for_all_acked(Duration(nanoseconds=int(self.ack_timeout * 1e9))):
                self.ack_timeouts += 1
        dt = time.monotonic() - t0
        self.ack_waits += 1
        self.ack_wait_s += dt
        self.ack_wait_max = max(self.ack_wait_max, dt)
        return self._ok()

    def _ack_summary(self) -> str:
        out = ""
        if self.max_unacked:
            out += (f"; {self.ack_waits} waits for acknowledgement ({self.ack_wait_s:.3f} s in "
                    f"total, longest {self.ack_wait_max:.3f} s, {self.ack_timeouts} timed out)")
        if self.pace_sub is not None:
            out += (f"; paced: {self.pace_holds} holds ({self.pace_hold_s:.3f} s), "
                    f"{self.pace_timeouts} timed out")
        return out

    def _take_pace(self):
        """Take every queued message of ``pace_topic``; keep the latest header stamp."""
        import struct

        sub = self.pace_sub
        while True:
            try:
                with sub.handle:
                    info = sub.handle.take_message(sub.msg_type, True)
            except Exception:
                return
            if info is None:
                return
            b = info[0]
            if len(b) >= 12:
                sec, nsec = struct.unpack_from("<iI" if b[1] == 1 else ">iI", b, 4)
                self.pace_ns = sec * 1_000_000_000 + nsec

    def _hold(self, t_ns: int) -> bool:
        """``pace_topic``: wait while the consumer's latest stamp is more than ``max_ahead``
        seconds of bag time behind ``t_ns`` (at most ``ack_timeout``). False when shutting down."""
        self._take_pace()
        lim = int(self.max_ahead * 1e9)
        if self.pace_ns is not None and t_ns - self.pace_ns <= lim:
            return True
        t0 = time.monotonic()
        self.pace_holds += 1
        while self._ok():
            self._take_pace()
            if self.pace_ns is not None and t_ns - self.pace_ns <= lim:
                break
            if time.monotonic() - t0 > self.ack_timeout:
                self.pace_timeouts += 1
                break
            time.sleep(0.001)
        self.pace_hold_s += time.monotonic() - t0
        return self._ok()

    def run(self) -> int:
        from rosgraph_msgs.msg import Clock
        from ._common import ns_stamp

        log = self.node.get_logger()
        if not self._wait_for_subscribers():
            return 3 if self._ok() else 0
        start_ns = self.reader.start_time + int(round(self.start_offset * 1e9))
        duration = max(self.reader.end_time - start_ns, 0) / 1e9
        log.info(f"replaying {self.bag} ({self.total} messages, {duration:.3f} s) at {self.rate:g}x"
                 f"{' in a loop' if self.loop else ''}")
        it = 0
        sent = 0
        unacked = 0
        t_run0 = time.monotonic()
        while self._ok():
            it += 1
            wall0 = None
            first_ns = None
            last_progress = time.monotonic()
            try:
                for conn, t_ns, raw in self.reader.messages(connections=self.conns):
                    if t_ns < start_ns:
                        continue
                    if wall0 is None:
                        wall0, first_ns = time.monotonic(), t_ns
                    if not self._sleep_until(wall0 + (t_ns - first_ns) / 1e9 / self.rate):
                        return 0
                    if self.pace_sub is not None and sent % 20 == 0 \
                            and (t_ns - first_ns) > self.max_ahead * 1e9:   # every 20th: CPU
                        if not self._hold(t_ns):
                            return 0
                        late = time.monotonic() - (wall0 + (t_ns - first_ns) / 1e9 / self.rate)
                        if late > 0:
                            wall0 += late
                    if self.clock_pub is not None:
                        self.clock_pub.publish(Clock(clock=ns_stamp(t_ns)))
                    self.pubs[conn.topic.lstrip("/")].publish(bytes(raw))
                    sent += 1
                    last_ns = t_ns
                    unacked += 1
                    if self.max_unacked and unacked >= self.max_unacked:
                        unacked = 0
                        if not self._wait_acked():
                            return 0
                        # a wait only shifts the schedule when it made the replay late: the
                        # next message goes out now, not in a burst catching up the wait
                        late = time.monotonic() - (wall0 + (t_ns - first_ns) / 1e9 / self.rate)
                        if late > 0:
                            wall0 += late
                    now = time.monotonic()
                    if self.progress_period > 0 and now - last_progress >= self.progress_period:
                        last_progress = now
                        log.info(f"bag time {(t_ns - start_ns) / 1e9:.2f}/{duration:.2f} s, "
                                 f"{sent} messages published")
            except Exception as e:  # corrupt chunk / truncated file
                print(f"{PROG}: error: bag {self.bag} is corrupt or truncated: "
                      f"{' '.join(str(e).split()) or type(e).__name__}", file=sys.stderr)
                return 2
            if wall0 is None:
                print(f"{PROG}: error: no messages after start_offset {self.start_offset:g} s", file=sys.stderr)
                return 2
            if not self.loop:
                break
            if self.pace_sub is not None:     # the consumer catches up (to max_ahead) before the jump back
                if not self._hold(last_ns):
                    return 0
                self.pace_ns = None
            log.info(f"loop {it} done, restarting{self._ack_summary()}")
        elapsed = time.monotonic() - t_run0
        from rclpy.duration import Duration
        for name, p in list(self.pubs.items()) + ([("/clock", self.clock_pub)] if self.clock_pub else []):
            if p.get_subscription_count() == 0:
                continue
            t_ack = time.monotonic()
            try:
                p.wait_for_all_acked(Duration(seconds=5))
            except Exception:
                pass
            log.debug(f"{name}: acknowledged in {time.monotonic() - t_ack:.3f} s")
        log.info(f"replay finished: {sent} messages in {elapsed:.3f} s "
                 f"({duration / elapsed if elapsed > 0 else float('inf'):.1f}x real time)"
                 f"{self._ack_summary()}")
        return 0


#: Fast DDS profile for the replay's own writers: a heartbeat every 20 ms instead of Fast
#: DDS's 3 s, so that subscribers acknowledge within milliseconds and ``max_unacked`` waits
#: are short (with the default period each wait lasted up to 2.8 s). Only writer timing;
#: rmw applies the ROS QoS (depth, reliability, ...) on top as usual.
_FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <publisher profile_name="fdi_replay_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>20000000</nanosec></heartbeatPeriod>
    </times>
  </publisher>
</profiles>
"""


def _fastdds_profile():
    """Write ``_FASTDDS_PROFILE`` to a temporary file and point Fast DDS at it, unless the
    user gave a profile file or another RMW. Returns the path to remove at exit, or None."""
    import os
    import tempfile

    rmw = os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if not rmw.startswith("rmw_fastrtps") or os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") \
            or os.environ.get("FASTDDS_DEFAULT_PROFILES_FILE"):
        return None
    try:
        fd, path = tempfile.mkstemp(prefix="fdi_replay_fastdds_", suffix=".xml")
        with os.fdopen(fd, "w") as fh:
            fh.write(_FASTDDS_PROFILE)
    except OSError:
        return None
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = path
    return path


def main(args=None) -> int:
    import os

    prof = _fastdds_profile()
    try:
        return run_node(PROG, args, Replay, spin=False)
    finally:
        if prof:
            os.environ.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
            try:
                os.unlink(prof)
            except OSError:
                pass


if __name__ == "__main__":
    sys.exit(main())
