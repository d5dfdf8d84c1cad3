"""The ``estimator`` node: the EKF parameter estimator (``ParameterEKF``) behind ROS topics.

Parameters are the ``ros__parameters`` of an estimator YAML (``config/ekf_*.yaml``, passed
to :meth:`EKFConfig.from_dict` and validated at start-up; the shipped file named by
``preset`` supplies defaults for keys not given) plus the node-level keys in
``NODE_PARAMS``. It subscribes ``actuator/joint_states`` and ``actuator/speed_command``
(relative names; for a ``rotor`` preset ``rotor/displacements`` and ``rotor/shaft``: the
message → y / command → u mapping is chosen by the model kind, ``adapters.py``) and pairs each measurement with the command of the same or latest earlier
stamp, as offline. The command of a stamp is final when a command stamped at or after it
has arrived (the two topics are separate DDS streams, so the command of the same stamp may
arrive just after the measurement), or, if the command stream falls silent for
``pairing_timeout`` seconds (steady clock), the latest earlier command is held ("held",
counted and warned). The estimate of measurement k does not depend on its own command
(``ParameterEKF.step`` predicts over (t_{k-1}, t_k] with the command stored at t_{k-1} and
stores u_k for the next interval): measurement k is stepped and its estimate published as
soon as the command of t_{k-1} is final, with the latest command known at or before t_k as a
provisional one; once the command of t_k is final it replaces the provisional one
(``ParameterEKF.set_input``) before the next step, so the results equal the offline run bit
for bit. Until a usable command has been seen since a (re)start, a measurement waits in a
queue for its own command (whether it is used at all depends on it). Each accepted measurement yields one ``fdi/estimate`` message stamped with the
measurement stamp (encoding in ``_common``). Repeated and slightly out-of-order stamps are
dropped and counted; a jump back by more than ``time_jump_threshold`` (a looped bag) resets
the filter; a stamp more than ``max_gap`` (EKF parameter) ahead is held: dropped if the
stream returns to the old timeline, a filter reset onto it if it continues there; NaN or
wrongly sized data is rejected and counted with the reason; gaps in the stamps (messages
lost upstream or dropped by QoS) are counted and the filter predicts across them. Its own
status goes to ``/diagnostics`` (ERROR when the NIS divergence guard re-initialised the
filter); ``~/reset`` (std_srvs/Trigger) restarts the filter.
"""
from __future__ import annotations

import bisect
import dataclasses
import math
import sys
import time
from collections import deque

from ._common import (PAIR_PARAMS, SCHED_PARAMS, StartupError, all_params, apply_sched,
                      check_pair_params, check_sched_params, declare, encode_estimate,
                      encode_estimate_cdr, key_values, run_node, stamp_ns, status_prefix,
                      warn_unapplied_sections)

PROG = "estimator"

#: node-level parameters (everything else goes to EKFConfig.from_dict)
NODE_PARAMS = {
    "measurement_topic": "actuator/joint_states",
    "command_topic": "actuator/speed_command",
    "estimate_topic": "fdi/estimate",
    "diagnostics_topic": "/diagnostics",
    "hardware_id": "industrial_actuator",
    "qos_depth": 1000,
    "pairing_timeout": 0.1,
    "time_jump_threshold": 0.5,
    "diagnostics_period": 1.0,
    "stats_window": 100,
    # publish the states' means/σ in fdi/estimate (θ, innovations and NIS always); the
    # rotor adapter defaults to false: 44 states cost ~1 ms per message to encode
    "publish_states": True,
    # publish every k-th estimate (1: all). The filter still processes every sample; the
    # rotor adapter defaults to 4 (2 kHz bags: 500 estimates/s for the detector)
    "publish_every": 1,
    # per executor wake, take every message already queued on both subscriptions (one wake
    # per batch instead of one per message); the rotor adapter defaults to true
    "take_all": False,
    # publish fdi/estimate as CDR bytes written in Python (nodes.cdr; the same message,
    # without building KeyValue objects and rclpy's conversion: 0.5 ms less per estimate of
    # the actuator, docs/PERFORMANCE.md) and read the actuator's JointStates from their CDR
    # bytes (adapters.parse_joint_state); false: rclpy's typed messages
    "raw_cdr": True,
    # real-time set-up and spinning of the process (_common.SCHED_PARAMS): sched_priority,
    # cpu_affinity, executor
    **SCHED_PARAMS,
    # the composed pair's intra-process handoff (_common.PAIR_PARAMS; ignored standalone)
    **PAIR_PARAMS,
}
DEFAULT_PRESET = "ekf_nl"


def build_config(params: dict):
    """EKFConfig from the node's parameters, the preset file's values as defaults."""
    from ..estimation.config import ConfigError, EKFConfig
    from ..paramfile import config_path
    from ._common import load_preset

    preset = params.get("preset", DEFAULT_PRESET)
    if not isinstance(preset, str) or not preset:
        raise StartupError(f"preset: expected a preset name such as 'ekf_nl', got {preset!r}")
    try:
        config_path(preset)
        have_file = True
    except FileNotFoundError:
        have_file = False
    if have_file:
        merged = load_preset(PROG, preset, "estimator")
    elif set(params) <= {"preset"}:
        raise StartupError(f"preset: no parameter file for preset {preset!r}; give one with "
                           f"--params-file or -p preset:=<name of a file in config/>")
    else:
        merged = {}
    merged.update(params)
    merged["preset"] = preset
    try:
        return EKFConfig.from_dict(merged)
    except ConfigError as e:
        raise StartupError(f"invalid estimator parameter: {e}") from None


def _node_class():
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from .adapters import ros_stamp

    class Estimator(Node):
        def __init__(self, argv=None):
            super().__init__("estimator", automatically_declare_parameters_from_overrides=True)
            warn_unapplied_sections(self, argv)
            p = {k: declare(self, k, v) for k, v in NODE_PARAMS.items()}
            self._check_node_params(p)
            self.p = p
            core = all_params(self, exclude=NODE_PARAMS)
            self.config = build_config(core)
            from ..estimation.ekf import ParameterEKF
            self.ekf = ParameterEKF(self.config)
            # message -> y and command -> u by the preset's model kind (actuator | rotor);
            # its topic/hardware_id defaults apply unless given explicitly
            from .adapters import adapter_for
            self.adapter = adapter_for(self.config, self.ekf)
            overrides = getattr(self, "_parameter_overrides", {})
            for k, v in self.adapter.defaults.items():
                if k not in overrides:
                    p[k] = v
            self._init_state()
            qos = QoSProfile(depth=p["qos_depth"], reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST)
            from diagnostic_msgs.msg import DiagnosticArray
            from sensor_msgs.msg import JointState
            from std_srvs.srv import Trigger
            self.pub = self.create_publisher(DiagnosticArray, p["estimate_topic"], qos)
            self.diag_pub = self.create_publisher(DiagnosticArray, p["diagnostics_topic"], 10)
            # an adapter with a CDR parser (the rotor's) gets raw bytes: rclpy's deserialiser
            # is a large part of the per-message cost at 2 kHz
            parse = getattr(self.adapter, "parse", None)
            if not p["raw_cdr"] and self.adapter.kind != "rotor":
                parse = None                     # the actuator's typed path (raw_cdr:=false)
            if parse is not None:
                from rclpy.serialization import deserialize_message

                def conv(b):
                    m = parse(b)
                    return m if m is not None else deserialize_message(b, JointState)
                self._conv = conv
            else:
                self._conv = lambda m: m
            self._taking = False
            # the composed pair's intra-process handoff (pair.py): the detector of this process,
            # handed each estimate before it is encoded and published; None: over DDS only
            self.local = None
            self.local_state = "off (standalone)"
            self.local_copies = None             # its LocalCopies (counters for the status)
            self.n_handed = 0
            raw = parse is not None
            self.meas_sub = self.create_subscription(
                JointState, p["measurement_topic"], lambda m: self._on_msg(self.on_measurement, m), qos, raw=raw)
            self.cmd_sub = self.create_subscription(
                JointState, p["command_topic"], lambda m: self._on_msg(self.on_command, m), qos, raw=raw)
            self.create_service(Trigger, "~/reset", self.on_reset)
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(min(p["pairing_timeout"] / 2, 0.05), self.on_pairing_timer, clock=steady)
            self.create_timer(p["diagnostics_period"], self.publish_status, clock=steady)
            # last: every thread rclpy and DDS have started by now gets the scheduling
            self.sched = apply_sched(p["sched_priority"], p["cpu_affinity"], self.get_logger())
            self.executor_kind = p["executor"]
            self.get_logger().info(
                f"preset {self.config.preset} (model {self.config.model}, estimating "
                f"{list(self.config.estimate)}); {p['measurement_topic']} + {p['command_topic']} "
                f"-> {p['estimate_topic']}")

        @staticmethod
        def _check_node_params(p):
            for k in ("measurement_topic", "command_topic", "estimate_topic", "diagnostics_topic",
                      "hardware_id"):
                if not isinstance(p[k], str) or not p[k]:
                    raise StartupError(f"parameter '{k}': expected a non-empty string, got {p[k]!r}")
            if not isinstance(p["publish_states"], bool):
                raise StartupError(f"parameter 'publish_states': expected true or false, "
                                   f"got {p['publish_states']!r}")
            for k in ("qos_depth", "stats_window", "publish_every"):
                v = p[k]
                if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                    raise StartupError(f"parameter '{k}': expected an integer >= 1, got {v!r}")
            for k in ("take_all", "raw_cdr"):
                if not isinstance(p[k], bool):
                    raise StartupError(f"parameter '{k}': expected true or false, got {p[k]!r}")
            for k in ("pairing_timeout", "time_jump_threshold", "diagnostics_period"):
                v = p[k]
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v)):
                    raise StartupError(f"parameter '{k}': expected a number > 0, got {v!r}")
                p[k] = float(v)
            check_sched_params(p)
            check_pair_params(p)

        def _init_state(self):
            self.pending = deque()       # (t_ns, stamp, y, steady arrival)
            # the last stepped measurement whose command is not final yet:
            # (t_ns, steady arrival, provisional command, step accepted) or None
            self.open = None
            # command timelines: a jump back by more than time_jump_threshold (a looped bag)
            # opens a new segment; measurements pair within segs[0] until they jump too
            self.segs = deque([([], [])])   # (stamps ns increasing, values)
            self.last_cmd_arrival = None
            self.last_meas_ns = None     # latest accepted measurement stamp
            self.epoch_ns = None         # filter time origin (first measurement after a reset)
            self.u_last = None           # last valid command used (held if one is malformed)
            self.counts = dict(measurements=0, processed=0, rejected=0, out_of_order=0,
                               duplicates=0, time_jump_resets=0, service_resets=0,
                               guard_trips=0, commands_held=0, no_command=0,
                               future_stamps=0, gaps=0, missing_samples=0)
            self.future = []             # measurements after a forward jump > max_gap, held
            self.last_problem = ""       # the latest reason a sample was not used
            self._why = {}               # t_ns -> why a malformed measurement is malformed
            self._reported = dict(self.counts)
            w = self.p["stats_window"]
            self.stamps = deque(maxlen=w)
            self.compute = deque(maxlen=w)
            self.nis = deque(maxlen=w)
            self.compute_max = 0.0
            self._warned = {}
            self._n_pub = 0              # estimates since the last filter (re)start

        def _warn(self, key, text, period=2.0):
            now = time.monotonic()
            if len(self._warned) > 200:
                self._warned.clear()
            if now - self._warned.get(key, -1e9) >= period:
                self._warned[key] = now
                self.get_logger().warning(text)

        # ------------------------------------------------------------ callbacks
        def _on_msg(self, cb, m):
            cb(self._conv(m))
            if self.p["take_all"] and not self._taking:
                self._take_all()

        def _take_all(self):
            """take_all: consume the messages already queued on both subscriptions in this
            wake (commands first, alternating), at most 2·qos_depth rounds."""
            self._taking = True
            try:
                for _ in range(2 * self.p["qos_depth"]):
                    got = False
                    for sub, cb in ((self.cmd_sub, self.on_command), (self.meas_sub, self.on_measurement)):
                        try:
                            with sub.handle:
                                info = sub.handle.take_message(sub.msg_type, sub.raw)
                        except Exception:  # rclpy internals changed: one message per wake
                            return
                        if info is not None:
                            got = True
                            cb(self._conv(info[0]))
                    if not got:
                        return
            finally:
                self._taking = False

        def on_measurement(self, msg):
            t_ns = stamp_ns(msg.header.stamp)
            c = self.counts
            c["measurements"] += 1
            last = self.last_meas_ns
            if last is not None and t_ns <= last:
                if t_ns == last:
                    c["duplicates"] += 1
                    self._warn("dup", f"dropped a measurement with a repeated stamp {t_ns / 1e9:.6f} s")
                    return
                if (last - t_ns) / 1e9 <= self.p["time_jump_threshold"]:
                    c["out_of_order"] += 1
                    self._warn("ooo", f"dropped an out-of-order measurement ({t_ns / 1e9:.6f} s "
                                      f"after {last / 1e9:.6f} s)")
                    return
                c["time_jump_resets"] += 1
                self.get_logger().warning(f"time jumped back from {last / 1e9:.3f} s to "
                                          f"{t_ns / 1e9:.3f} s (looped bag?): filter reset")
                self._drain(force=True)   # the old timeline's waiting measurements, held
                self._reset_filter()
                # move to the commands' next timeline, or, if the command stream has not
                # jumped back yet, start an empty one (the old commands must not pair)
                if len(self.segs) > 1:
                    self.segs.popleft()
                else:
                    self.segs[0] = ([], [])
            entry = (t_ns, msg.header.stamp, self.adapter.measurement(msg), time.monotonic())
            if not all(math.isfinite(v) for v in entry[2]):
                if len(self._why) > 1000:
                    self._why.clear()
                self._why[t_ns] = self._problem(msg)
            if self._forward_jump(entry):
                return
            T_ns = self.config.sample_time * 1e9
            if last is not None and t_ns > last and t_ns - last >= 1.5 * T_ns:
                c["gaps"] += 1                    # samples lost upstream or dropped by QoS
                c["missing_samples"] += int(round((t_ns - last) / T_ns)) - 1
                self._warn("gap", f"gap in measurement stamps: {last / 1e9:.6f} s -> "
                                  f"{t_ns / 1e9:.6f} s; the filter predicts across it")
            self.last_meas_ns = t_ns
            if self.epoch_ns is None:   # as read_actuator_bag: time from the first measurement
                self.epoch_ns = t_ns
            self.pending.append(entry)
            self._drain()

        def _problem(self, msg):
            if getattr(self.adapter, "kind", "") == "actuator":
                from ..bagio.actuator_bag import measurement_problem
                why = measurement_problem(msg)
                if why:
                    return why
            return (f"NaN/inf or missing values (name {list(msg.name)}, {len(msg.position)} "
                    f"positions, {len(msg.velocity)} velocities)")

        def _forward_jump(self, entry) -> bool:
            """A stamp more than ``max_gap`` after the previous one is held, not predicted
            across: dropped (``future_stamps``) if the next measurement returns to the old
            timeline, or, if the next one continues from it, the filter resets onto the new
            timeline (``time_jump_resets``) starting at the held one. True when handled."""
            gap_ns = self.config.max_gap * 1e9
            t_ns, last, c = entry[0], self.last_meas_ns, self.counts
            fut = self.future
            if gap_ns <= 0 or last is None or t_ns - last <= gap_ns:
                if fut:
                    c["future_stamps"] += len(fut)
                    self.last_problem = (f"dropped a measurement stamped {fut[0][0] / 1e9:.6f} s, "
                                         f"{(fut[0][0] - last) / 1e9:.6g} s after the previous one "
                                         f"(> max_gap {self.config.max_gap:g} s)")
                    self._warn("future", self.last_problem)
                    fut.clear()
                return False
            if fut and 0 < t_ns - fut[-1][0] <= gap_ns:
                c["time_jump_resets"] += 1
                self.get_logger().warning(
                    f"time jumped ahead from {last / 1e9:.3f} s to {fut[0][0] / 1e9:.3f} s "
                    f"(> max_gap {self.config.max_gap:g} s) and continues there: filter reset")
                self._drain(force=True)
                self._reset_filter()
                held = list(fut) + [entry]
                fut.clear()
                self.epoch_ns = held[0][0]
                self.last_meas_ns = t_ns
                self.pending.extend(held)
                self._drain()
                return True
            if fut:
                c["future_stamps"] += len(fut)
                fut.clear()
            fut.append(entry)
            return True

        def on_command(self, msg):
            t_ns = stamp_ns(msg.header.stamp)
            ts, vs = self.segs[-1]
            if ts and (ts[-1] - t_ns) / 1e9 > self.p["time_jump_threshold"]:
                self.segs.append(([], []))          # the command stream jumped back
                if len(self.segs) > 3:
                    self.segs.popleft()
                ts, vs = self.segs[-1]
            k = bisect.bisect_left(ts, t_ns)        # a repeat or reordering replaces the tail
            del ts[k:], vs[k:]
            ts.append(t_ns)
            vs.append(self.adapter.command(msg))
            if len(ts) > 4 * self.p["qos_depth"]:
                del ts[: 2 * self.p["qos_depth"]], vs[: 2 * self.p["qos_depth"]]
            self.last_cmd_arrival = time.monotonic()
            self._drain()

        def on_pairing_timer(self):
            if self.pending or self.open is not None:
                self._take_queued_commands()
                self._drain(check_timeout=True)

        def _take_queued_commands(self):
            """Before declaring the command stream silent, consume commands that are already
            queued in the middleware but not yet dispatched (a CPU-starved executor runs this
            timer late; its callback times then say nothing about the stream)."""
            sub = self.cmd_sub
            for _ in range(self.p["qos_depth"]):
                try:
                    with sub.handle:
                        info = sub.handle.take_message(sub.msg_type, sub.raw)
                except Exception:  # rclpy internals changed: fall back to callback times
                    return
                if info is None:
                    return
                self.on_command(self._conv(info[0]))

        def on_reset(self, request, response):
            self.counts["service_resets"] += 1
            self._reset_filter()   # last_meas_ns kept: a later jump back is still detected
            self.get_logger().info("filter reset by service call")
            response.success = True
            response.message = "filter reset; it restarts at the next measurement"
            return response

        def _reset_filter(self):
            self.ekf.reset()
            self.epoch_ns = None
            self.u_last = None
            self.pending.clear()
            self.open = None
            self._why.clear()

        # ------------------------------------------------------------ processing
        def _drain(self, check_timeout=False, force=False):
            """Process what can be processed. The estimate of measurement k depends on the
            commands before t_k only (the filter predicts over (t_{k-1}, t_k] with the command
            in force there, ParameterEKF.step): k is stepped as soon as the command of
            t_{k-1} is final (``open`` resolved), with the latest command at or before t_k as
            a provisional one; when the command of t_k is final (a command stamped at or
            after t_k arrived, or held as before), it replaces the provisional one
            (``ParameterEKF.set_input``) before the next step. Until a usable command has
            been seen since a (re)start (``u_last`` None) a measurement waits for its own
            command as before, so whether it is used at all is decided as offline."""
            now = time.monotonic()
            pending = self.pending
            while True:
                op = self.open
                if op is not None:
                    held = self._final(op[0], op[1], now, check_timeout, force, len(pending) + 1)
                    if held is None:
                        return
                    self.open = None
                    self._finalize(op, held)
                if not pending:
                    return
                t_ns, stamp, y, arrived = pending[0]
                if self.u_last is not None:
                    u = self._provisional(t_ns)
                    if u is not None:
                        pending.popleft()
                        self.open = (t_ns, arrived, u, self._process(t_ns, stamp, y, u))
                        continue
                held = self._final(t_ns, arrived, now, check_timeout, force, len(pending))
                if held is None:
                    return
                pending.popleft()
                u = self._resolve(t_ns, held)
                if u is not None:
                    self._process(t_ns, stamp, y, u)

        def _final(self, t_ns, arrived, now, check_timeout, force, waiting):
            """Whether the command for the stamp t_ns is final: False (a command stamped at
            or after it arrived), True (held: the timeline has no more commands, the command
            stream was silent for pairing_timeout, forced, or more than qos_depth
            measurements wait), None (not yet)."""
            ts = self.segs[0][0]
            if ts and ts[-1] >= t_ns:
                return False
            if len(self.segs) > 1:              # no more commands for this timeline
                return True
            to = self.p["pairing_timeout"]
            if check_timeout and now - arrived >= to and (
                    self.last_cmd_arrival is None or now - self.last_cmd_arrival >= to):
                return True
            if force or waiting > self.p["qos_depth"]:
                return True
            return None

        def _provisional(self, t_ns):
            """The latest command at or before t_ns known now (the last valid one used if it
            is malformed), or None if there is none; nothing counted."""
            ts, vs = self.segs[0]
            if ts and ts[-1] <= t_ns:
                u = vs[-1]
            else:
                k = bisect.bisect_right(ts, t_ns) - 1
                if k < 0:
                    return None
                u = vs[k]
            return u if self.adapter.valid(u) else self.u_last

        def _finalize(self, op, held):
            """The command of a stepped measurement is final: resolve it as offline (counted,
            held, last valid one) and, if it is not the provisional one the step stored,
            replace the stored command before the next step."""
            from ..estimation.ekf import RejectedSample

            t_ns, _, u_prov, stepped = op
            u = self._resolve(t_ns, held)
            if u is None or not stepped or u == u_prov:
                return
            try:
                self.ekf.set_input(self.adapter.u_vector(u, t_ns))
            except RejectedSample as e:
                self.last_problem = (f"the command for the measurement at {t_ns / 1e9:.6f} s "
                                     f"is not usable ({e}): the provisional one is kept")
                self._warn("setinput", self.last_problem)

        def _resolve(self, t_ns, held):
            """The command for the measurement at t_ns (latest stamp at or before it; the last
            valid one if that is malformed), counted and warned; None: not used."""
            c = self.counts
            ts, vs = self.segs[0]
            k = bisect.bisect_right(ts, t_ns) - 1
            if k < 0:
                c["no_command"] += 1
                self._warn("nocmd", f"no speed command at or before {t_ns / 1e9:.6f} s on "
                                    f"{self.p['command_topic']}: measurement not used")
                return None
            if held:
                c["commands_held"] += 1
                self._warn("held", f"no speed command arrived for the measurement at "
                                   f"{t_ns / 1e9:.6f} s: holding the one of {ts[k] / 1e9:.6f} s")
            u = vs[k]
            if not self.adapter.valid(u):        # a malformed command: hold the last good one
                if self.u_last is None:
                    c["no_command"] += 1
                    self._warn("nocmd", f"no valid speed command at or before {t_ns / 1e9:.6f} s")
                    return None
                c["commands_held"] += 1
                self._warn("held", f"invalid speed command at {ts[k] / 1e9:.6f} s: holding the last valid one")
                u = self.u_last
            self.u_last = u
            return u

        def _process(self, t_ns, stamp, y, u) -> bool:
            """Step the filter with the measurement and the command u; publish. True when the
            step was accepted (the filter holds the command it stored)."""
            from ..estimation.ekf import RejectedSample

            c = self.counts
            t = (t_ns - self.epoch_ns) / 1e9
            t0 = time.perf_counter()
            try:
                r = self.ekf.step(t, y, self.adapter.u_vector(u, t_ns))
            except RejectedSample as e:
                c["rejected"] += 1
                why = self._why.pop(t_ns, None) or str(e)
                self.last_problem = f"rejected the measurement at {t_ns / 1e9:.6f} s: {why}"
                self._warn("rej:" + why, self.last_problem)   # each distinct reason logged
                return False
            dt = time.perf_counter() - t0
            self.compute.append(dt)
            self.compute_max = max(self.compute_max, dt)
            self.stamps.append(t_ns)
            self.nis.append(r.nis)
            c["processed"] += 1
            if r.guard_tripped:
                c["guard_trips"] += 1
                self.last_problem = (f"NIS divergence guard tripped at {t_ns / 1e9:.6f} s (mean NIS "
                                     f"over {self.config.guard_window} samples > "
                                     f"{self.config.guard_nis:g}): filter re-initialised")
                self._warn("guard", self.last_problem)
            if r.reset:
                self._n_pub = 0
            self._n_pub += 1
            if (self._n_pub - 1) % self.p["publish_every"]:
                return True                      # publish_every: the first, then every k-th
            if not self.p["publish_states"]:     # θ only (the detector's input)
                nx = self.ekf.nx
                r = dataclasses.replace(r, names=r.names[nx:], z=r.z[nx:], sigma=r.sigma[nx:])
            local = self.local
            if local is not None:                # the pair's detector: /diagnostics first
                local.on_local_result(int(stamp.sec), int(stamp.nanosec), r, self.epoch_ns)
                self.n_handed += 1
            if self.p["raw_cdr"]:
                msg = encode_estimate_cdr(int(stamp.sec), int(stamp.nanosec), r,
                                          self.p["hardware_id"], epoch_ns=self.epoch_ns)
            else:
                msg = encode_estimate(ros_stamp(stamp), r, self.p["hardware_id"],
                                      epoch_ns=self.epoch_ns)
            if local is not None:
                if not self.p["raw_cdr"]:        # the bytes, as the detector recognises its copy
                    from rclpy.serialization import serialize_message
                    msg = serialize_message(msg)
                local.copies.add(msg)            # its DDS copy, to be skipped
            self.pub.publish(msg)
            return True

        # ------------------------------------------------------------ diagnostics
        def publish_status(self):
            from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

            c = self.counts
            new = {k: c[k] - self._reported[k] for k in c}
            self._reported = dict(c)
            rate = math.nan
            if len(self.stamps) >= 2 and self.stamps[-1] > self.stamps[0]:
                rate = (len(self.stamps) - 1) / ((self.stamps[-1] - self.stamps[0]) / 1e9)
            nis_mean = sum(self.nis) / len(self.nis) if self.nis else math.nan
            comp = sum(self.compute) / len(self.compute) if self.compute else math.nan
            problems = [k for k in ("rejected", "out_of_order", "duplicates", "commands_held",
                                    "no_command", "future_stamps", "gaps", "missing_samples")
                        if new[k]]
            if new["guard_trips"]:
                level = DiagnosticStatus.ERROR
                msg = (f"filter diverged: NIS divergence guard tripped {new['guard_trips']} time(s) "
                       f"since last report (mean NIS over {self.config.guard_window} samples > "
                       f"{self.config.guard_nis:g}); filter re-initialised")
            elif problems:
                level = DiagnosticStatus.WARN
                msg = "since last report: " + ", ".join(f"{new[k]} {k.replace('_', ' ')}" for k in problems)
            elif c["processed"] == 0:
                level, msg = DiagnosticStatus.OK, "waiting for measurements"
            else:
                level = DiagnosticStatus.OK
                msg = f"filtering at {rate:.1f} Hz (stamps), mean NIS {nis_mean:.2f}"
            pairs = [("preset", self.config.preset), ("model", self.config.model)]
            pairs += [(k, str(v)) for k, v in c.items()]
            pairs += [("pending", str(len(self.pending))), ("update_rate", rate),
                      ("nis_mean", nis_mean), ("nis_last", self.nis[-1] if self.nis else math.nan),
                      ("compute_ms_mean", comp * 1e3), ("compute_ms_max", self.compute_max * 1e3),
                      ("estimate_subscribers", str(self.pub.get_subscription_count())),
                      ("last_stamp", self.stamps[-1] / 1e9 if self.stamps else math.nan),
                      ("last_problem", self.last_problem), ("scheduling", self.sched),
                      ("intra_process", self.local_state)]
            if self.local_copies is not None:   # estimates handed over; their DDS copies
                pairs += [("intra_process_handed", str(self.n_handed)),
                          ("intra_process_copies_skipped", str(self.local_copies.skipped)),
                          ("intra_process_copies_lost", str(self.local_copies.lost))]
            st = DiagnosticStatus(level=level, name=f"{status_prefix(self)}: filter",
                                  hardware_id=self.p["hardware_id"], message=msg,
                                  values=key_values(pairs))
            arr = DiagnosticArray()
            arr.header.stamp = self.get_clock().now().to_msg()
            arr.status = [st]
            self.diag_pub.publish(arr)

    return Estimator


def main(args=None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    return run_node(PROG, argv, lambda: _node_class()(argv))


if __name__ == "__main__":
    sys.exit(main())
