"""Shared plumbing of the fdi_ros nodes: start-up/shutdown, parameters, diagnostics, estimates.

Everything here is a thin helper around rclpy so that the nodes stay adapters: ``run_node``
initialises rclpy with the command-line arguments (``--ros-args`` pass through), turns
configuration errors into one-line messages with exit code 2, and maps SIGINT
(``KeyboardInterrupt``) and SIGTERM (``ExternalShutdownException``) to a clean exit 0.
The estimate encoding (``encode_estimate``/``decode_estimate``) defines the
``fdi/estimate`` topic: a ``diagnostic_msgs/DiagnosticArray`` with one status named
``estimate`` whose KeyValues are ``<name>`` = mean, ``<name>.sigma`` = σ (``repr(float)``
so values round-trip bit for bit), ``<output>.innovation``, ``<output>.innovation_sigma``,
``S.<out_i>.<out_j>``, ``nis``, ``reset``, ``guard_tripped``, ``time`` and ``epoch_ns``;
see docs/NODES.md.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import yaml

#: parameters every rclpy node has; never handed to the core configuration classes
ROS_BUILTIN_PARAMS = {"use_sim_time", "start_type_description_service"}
#: node-level parameters declared by the helpers (input_subscription, reset_service)
HELPER_PARAMS = {"input_timeout", "allow_reset"}


class StartupError(Exception):
    """A node cannot start: bad parameter, missing file. The message is shown as is, after
    ``<prog>: error:``; ``prog`` names the node it belongs to when several share a process
    (the composed pair), so the line is the same as the standalone node's."""

    def __init__(self, msg, prog=None):
        super().__init__(msg)
        self.prog = prog


# ----------------------------------------------------------------------------- running
def run_node(prog: str, args, build, spin=True) -> int:
    """Initialise rclpy with ``args``, build the node with ``build(context)``, spin it.

    ``build`` returns a node, or a list of nodes (the composed pair: one executor for all,
    their ``executor_kind`` must agree), spun until shutdown, or, when ``spin`` is False, an
    object with ``run() -> int`` (the replay). Returns the process exit code."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    argv = [prog] + list(sys.argv[1:] if args is None else args)
    try:
        rclpy.init(args=argv)
    except Exception as e:  # e.g. an unparsable --params-file
        print(f"{prog}: error: cannot initialise ROS: {_one_line(e)}", file=sys.stderr)
        return 2
    node = None
    try:
        try:
            from ..slowstart import compile_notice

            with compile_notice(prog):   # a cold numba cache: say so within 2 s
                node = build()
        except StartupError as e:
            print(f"{e.prog or prog}: error: {e}", file=sys.stderr)
            return 2
        except ValueError as e:  # rclpy refuses some parameter values while declaring them
            print(f"{prog}: error: {_one_line(e)}", file=sys.stderr)
            return 2
        except ModuleNotFoundError as e:  # a missing runtime dependency
            print(f"{prog}: error: the Python package {(e.name or str(e)).split('.')[0]!r} "
                  f"is not installed", file=sys.stderr)
            return 2
        if not spin:
            return int(node.run() or 0)
        nodes = list(node) if isinstance(node, (list, tuple)) else [node]
        ex = SingleThreadedExecutor()
        for n in nodes:
            ex.add_node(n)
        if getattr(nodes[0], "executor_kind", "single") == "lean":
            spin_lean(nodes, ex)
        else:
            ex.spin()
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        for n in (node if isinstance(node, (list, tuple)) else [node]):
            if n is not None:
                try:
                    n.destroy_node()
                except Exception:
                    pass
        rclpy.try_shutdown()


#: the ``executor`` node parameter: ``lean`` (default) waits on the node's subscriptions,
#: timers and services in one rcl wait set built once and dispatches them directly;
#: ``single`` is rclpy's SingleThreadedExecutor
EXECUTORS = ("lean", "single")


def spin_lean(node, executor, housekeeping_period: float = 1.0) -> None:
    """Spin ``node`` (or a list of nodes of one context: one wait set for all of them, the
    first node's entities first) with a lean loop instead of ``executor.spin()``.

    rclpy's SingleThreadedExecutor rebuilds its wait set in Python on every wake (every
    subscription, timer, service, QoS event handler and guard condition of the node, through
    generators, ExitStacks and Tasks), with two or three wakes per measurement: several times
    the filter step's CPU (docs/PERFORMANCE.md). This loop builds
    one ``rcl`` wait set for the node's subscriptions, timers and services once, and per
    wake clears and refills it (C calls) and calls the ready callbacks itself, one message
    per ready subscription per wake (readiness is level-triggered, so a queue drains over
    consecutive wakes, interleaved as the executor would). Everything else (QoS event
    handlers, guard conditions, entities created after the start) is left to ``executor``,
    spun without blocking every ``housekeeping_period`` seconds and whenever the node's
    entities change. SIGINT is seen at least every 0.1 s (the wait's timeout);
    SIGTERM/shutdown raises ``ExternalShutdownException`` as the executor does."""
    import time as _time
    from contextlib import ExitStack

    from rclpy.executors import (ConditionReachedException, ExternalShutdownException,
                                 ShutdownException, TimeoutException)
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.subscription import Subscription

    nodes = list(node) if isinstance(node, (list, tuple)) else [node]
    ctx = nodes[0].context
    with_info = Subscription.CallbackType.WithMessageInfo

    def entities():
        return ([x for n in nodes for x in n.subscriptions], [x for n in nodes for x in n.timers],
                [x for n in nodes for x in n.services])

    def housekeeping():
        for _ in range(64):      # every ready entity, one callback each (bounded)
            try:
                handler, _e, _n = executor.wait_for_ready_callbacks(timeout_sec=0)
            except (TimeoutException, ShutdownException, ConditionReachedException):
                return
            handler()
            if handler.exception() is not None:
                raise handler.exception()

    while ctx.ok():
        subs, timers, srvs = entities()
        sizes = (len(subs), len(timers), len(srvs))
        with ExitStack() as stack:
            for e in subs + timers + srvs:
                stack.enter_context(e.handle)
            stack.enter_context(ctx.handle)
            ws = _rclpy.WaitSet(len(subs), 0, len(timers), 0, len(srvs), 0, ctx.handle)
            sh = [(x.handle, x.handle.pointer, x) for x in subs]
            th = [(x.handle, x.handle.pointer, x) for x in timers]
            vh = [(x.handle, x.handle.pointer, x) for x in srvs]
            next_house = _time.monotonic() + housekeeping_period
            while True:
                ws.clear_entities()
                for h, _p, _x in sh:
                    ws.add_subscription(h)
                for h, _p, _x in th:
                    ws.add_timer(h)
                for h, _p, _x in vh:
                    ws.add_service(h)
                ws.wait(100_000_000)
                if not ctx.ok():
                    raise ExternalShutdownException()
                ready = ws.get_ready_entities("timer")
                if ready:
                    for h, ptr, t in th:
                        if ptr in ready and h.is_timer_ready():
                            h.call_timer()
                            t.callback()
                ready = ws.get_ready_entities("subscription")
                if ready:
                    for h, ptr, sub in sh:
                        if ptr in ready:
                            r = h.take_message(sub.msg_type, sub.raw)
                            if r is not None:
                                if sub._callback_type is with_info:
                                    sub.callback(r[0], r[1])
                                else:
                                    sub.callback(r[0])
                ready = ws.get_ready_entities("service")
                if ready:
                    for h, ptr, srv in vh:
                        if ptr in ready:
                            request, header = h.service_take_request(srv.srv_type.Request)
                            if header is not None:
                                srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
                now = _time.monotonic()
                if now >= next_house:
                    next_house = now + housekeeping_period
                    housekeeping()
                    if not ctx.ok():
                        raise ExternalShutdownException()
                    if tuple(map(len, entities())) != sizes:
                        break            # entities added or removed: rebuild the wait set


def _one_line(e: BaseException) -> str:
    s = " ".join(str(e).split())
    return s or type(e).__name__


# ----------------------------------------------------------------------------- scheduling
#: node-level scheduling parameters shared by replay, estimator and detector (docs/NODES.md)
SCHED_PARAMS = {
    # 0: the normal scheduler (default). 1-99: every thread of the process runs SCHED_FIFO at
    # this priority (real-time; needs root or CAP_SYS_NICE, or an rtprio limit)
    "sched_priority": 0,
    # CPU numbers the process's threads may run on ([]: unchanged)
    "cpu_affinity": [],
    # how the node is spun: "lean" (spin_lean) or "single" (rclpy's SingleThreadedExecutor)
    "executor": "lean",
}


def check_sched_params(p) -> None:
    """Validate ``sched_priority``/``cpu_affinity`` in the node's parameters ``p`` (in
    place: ``cpu_affinity`` becomes a list of ints); StartupError with the reason."""
    import os

    v = p["sched_priority"]
    hi = os.sched_get_priority_max(os.SCHED_FIFO) if hasattr(os, "SCHED_FIFO") else 99
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= hi:
        raise StartupError(f"parameter 'sched_priority': expected an integer 0 (normal scheduler) "
                           f"or 1-{hi} (SCHED_FIFO priority), got {v!r}")
    if v and not hasattr(os, "sched_setscheduler"):
        raise StartupError("parameter 'sched_priority': this platform has no sched_setscheduler")
    cpus = p["cpu_affinity"]
    if cpus is None or cpus == "":
        cpus = []
    if isinstance(cpus, int) and not isinstance(cpus, bool):
        cpus = [cpus]
    n = os.cpu_count() or 1
    if not isinstance(cpus, list) or any(isinstance(c, bool) or not isinstance(c, int)
                                         or not 0 <= c < n for c in cpus):
        raise StartupError(f"parameter 'cpu_affinity': expected a list of CPU numbers 0-{n - 1} "
                           f"([] = all), got {cpus!r}")
    p["cpu_affinity"] = sorted(set(cpus))
    if p.get("executor", "lean") not in EXECUTORS:
        raise StartupError(f"parameter 'executor': expected one of {', '.join(EXECUTORS)}, "
                           f"got {p.get('executor')!r}")


#: node-level parameters of the composed pair (``nodes/pair.py``), declared by both nodes so
#: that one parameter file serves the pair and the standalone nodes (which ignore them)
PAIR_PARAMS = {
    # the pair hands each estimate to its detector in the process, before publishing it on
    # fdi/estimate (still published, unchanged); false: the detector takes it over DDS
    "intra_process": True,
}


def check_pair_params(p) -> None:
    """Validate :data:`PAIR_PARAMS` in the node's parameters ``p``; StartupError with the reason."""
    v = p["intra_process"]
    if not isinstance(v, bool):
        raise StartupError(f"parameter 'intra_process': expected true (the composed pair hands "
                           f"each estimate to its detector in the process) or false (over DDS "
                           f"only), got {v!r}")


class LocalCopies:
    """The estimates a composed pair's detector was handed in the process (the intra-process
    handoff), expected back over DDS from its own process's publisher: the detector skips
    those copies so that it handles each estimate once, and still handles what other
    publishers on the topic send. rclpy 7.1 gives no publisher GID in the message info (only
    the DDS timestamps and sequence numbers) and does not expose rcl's
    ``ignore_local_publications``, so a copy is recognised by its bytes: the raw bytes a
    subscription takes are exactly the bytes published. DDS delivers one writer's samples in
    order, so a copy normally matches the oldest expected one; when it matches a later one,
    the earlier ones never arrived (QoS drops, before matching) and are forgotten. At most
    ``maxlen`` are kept. A message of another publisher that is byte for byte a copy still
    expected (the same estimate, stamp and values, from a duplicate estimator) cannot be told
    apart and is taken for the local copy. ROS-free."""

    __slots__ = ("q", "skipped", "lost")

    def __init__(self, maxlen: int):
        from collections import deque

        self.q = deque(maxlen=maxlen)
        self.skipped = 0      # DDS copies recognised and skipped
        self.lost = 0         # expected copies that never arrived

    def add(self, buf) -> None:
        self.q.append(buf)

    def is_local(self, buf) -> bool:
        """True (and forgotten) if ``buf`` is the DDS copy of an estimate handed over."""
        q = self.q
        if not q:
            return False
        if buf == q[0]:
            q.popleft()
            self.skipped += 1
            return True
        for i, x in enumerate(q):
            if x == buf:
                for _ in range(i + 1):
                    q.popleft()
                self.lost += i
                self.skipped += 1
                return True
        return False


#: while not None (``deferred_sched``): apply_sched records its calls here instead of acting
_SCHED_DEFERRED = None


class deferred_sched:
    """``with deferred_sched() as calls:`` nodes constructed inside call :func:`apply_sched`
    as usual, but nothing is applied: each call is recorded in ``calls`` as
    ``(priority, cpus)`` (and answers "deferred"), so that a process holding several nodes
    (the composed pair) applies the scheduling once, after all of them exist."""

    def __enter__(self):
        global _SCHED_DEFERRED
        self.calls = []
        _SCHED_DEFERRED = self.calls
        return self.calls

    def __exit__(self, *exc):
        global _SCHED_DEFERRED
        _SCHED_DEFERRED = None


def apply_sched(priority: int, cpus=(), logger=None) -> str:
    """Put every thread of this process (rclpy's and the DDS threads already started; threads
    started later inherit it) under SCHED_FIFO ``priority`` (0: leave the scheduler alone)
    and onto ``cpus`` (empty: leave the affinity alone). Not being permitted is a warning, not
    an error: the node runs with the normal scheduler. Returns what is in effect, in words
    (the nodes report it in their status)."""
    import os

    if _SCHED_DEFERRED is not None:
        _SCHED_DEFERRED.append((priority, list(cpus)))
        return "deferred"
    tids = []
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    done = []
    if cpus:
        try:
            for t in tids:
                try:
                    os.sched_setaffinity(t, cpus)
                except ProcessLookupError:   # the thread ended meanwhile
                    pass
            done.append(f"CPUs {','.join(map(str, cpus))}")
        except OSError as e:
            msg = f"cpu_affinity {list(cpus)} not applied: {e.strerror or e}"
            done.append(msg)
            if logger is not None:
                logger.warning(msg)
    if priority:
        try:
            for t in tids:
                try:
                    os.sched_setscheduler(t, os.SCHED_FIFO, os.sched_param(priority))
                except ProcessLookupError:
                    pass
            done.insert(0, f"SCHED_FIFO {priority}")
        except OSError as e:
            msg = (f"sched_priority {priority} not applied ({e.strerror or e}): SCHED_FIFO needs root, "
                   f"CAP_SYS_NICE or an rtprio limit (ulimit -r, /etc/security/limits.conf); "
                   f"running with the normal scheduler")
            done.insert(0, "normal scheduler (SCHED_FIFO refused)")
            if logger is not None:
                logger.warning(msg)
        else:
            if logger is not None:
                logger.info(f"real-time scheduling: SCHED_FIFO priority {priority} on {len(tids)} threads")
    return "; ".join(done) or "normal scheduler"


# ----------------------------------------------------------------------------- parameters
def descriptor(spec=None, description: str = "", read_only: bool | None = None):
    """The ``ParameterDescriptor`` of a schema entry (``fdi_ros.params.Param``): its
    description (with unit, range and default), ``read_only`` unless it is live, an integer or
    floating-point range where one applies. Dynamic typing stays on (an integer is accepted
    where a number is expected, as before); the node's own validation decides the rest."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    d = ParameterDescriptor(dynamic_typing=True)
    if spec is None:
        d.description = description
        d.read_only = bool(read_only)
        return d
    text = spec.description
    extra = [x for x in (f"unit {spec.unit}" if spec.unit else "", spec.range_text(),
                         f"default {spec.default_shown()}") if x]
    d.description = text + (" (" + "; ".join(extra) + ")" if extra else "")
    d.read_only = (not spec.live) if read_only is None else bool(read_only)
    if spec.choices:
        d.additional_constraints = "one of " + ", ".join(str(c) for c in spec.choices)
    elif spec.type in ("int", "int_list") and (spec.min is not None or spec.max is not None):
        lo = int(spec.min) + (1 if spec.min_open else 0) if spec.min is not None else -2**62
        hi = int(spec.max) - (1 if spec.max_open else 0) if spec.max is not None else 2**62
        if spec.type == "int":
            d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    elif spec.type == "float" and (spec.min is not None or spec.max is not None):
        lo = float(spec.min) if spec.min is not None else -sys.float_info.max
        hi = float(spec.max) if spec.max is not None else sys.float_info.max
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    return d


def _schema_for(node):
    """The parameter schema (``fdi_ros.params``) of a node: its class's ``PARAM_SCHEMA`` or
    the node schema of its name (estimator, detector, replay)."""
    from .. import params

    sch = getattr(node, "PARAM_SCHEMA", None)
    if sch is None:
        kind = {"Estimator": "estimator", "Detector": "detector"}.get(type(node).__name__,
                                                                         node.get_name())
        sch = params.NODES.get(kind, ())
    return params.by_name(sch)


def declare(node, name: str, default, spec=None):
    """Declare ``name`` (if an override did not already) with dynamic typing and its schema
    descriptor (description, range, read-only unless live); return its value."""
    if spec is None:
        spec = _schema_for(node).get(name)
    desc = descriptor(spec, read_only=True) if spec is None else descriptor(spec)
    if not node.has_parameter(name):
        try:
            node.declare_parameter(name, default, desc)
        except Exception:   # an override outside the range: the node's check names it
            del desc.floating_point_range[:], desc.integer_range[:]
            node.declare_parameter(name, default, desc)
    else:
        set_descriptor(node, name, desc)
    v = param_value(node, name, default)
    if name.endswith("_topic") or name.endswith("_topics"):
        for t in (v if isinstance(v, (list, tuple)) else [v]):
            check_topic_name(node, name, t)
    return v


def check_topic_name(node, param: str, topic) -> None:
    """Refuse a topic parameter rcl cannot expand (``bad topic!``) with a
    :class:`StartupError` naming the parameter, instead of rclpy's traceback when the
    subscription or publisher is created. Empty strings (``pace_topic``: off) pass."""
    if not isinstance(topic, str) or not topic:
        return
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name

    try:
        validate_full_topic_name(expand_topic_name(topic, node.get_name(), node.get_namespace()))
    except Exception as e:  # ValueError (expansion) or InvalidTopicNameException
        text = str(e).splitlines()[0] if str(e) else type(e).__name__
        reason = text.split(" is invalid: ", 1)[-1].split(", at ", 1)[0]
        reason = reason.replace("Invalid topic name: ", "").rstrip(":")
        raise StartupError(f"parameter '{param}': invalid topic name {topic!r}: {reason}") from None


def set_descriptor(node, name: str, desc) -> None:
    """Give an already declared parameter (an override declared automatically) ``desc``."""
    try:
        node.set_descriptor(name, desc)
    except Exception:   # a value outside the range: the node's validation names it
        pass


def describe_core(node, names, schema_of, live_default=False) -> None:
    """Descriptors for the core parameters declared from overrides (flat dotted names):
    ``schema_of(name)`` gives the schema entry or None (then a generic read-only one)."""
    for name in names:
        if name in ROS_BUILTIN_PARAMS or name.startswith("qos_overrides.") or not node.has_parameter(name):
            continue
        spec = schema_of(name)
        set_descriptor(node, name, descriptor(spec) if spec is not None else descriptor(
            None, f"{name} (see docs/NODES.md)", read_only=not live_default))


def param_value(node, name: str, default=None):
    from rclpy.exceptions import ParameterUninitializedException

    try:
        v = node.get_parameter(name).value
    except ParameterUninitializedException:
        return default
    return plain(v) if v is not None else default


def plain(v):
    """ROS parameter value → plain Python (array.array → list)."""
    if isinstance(v, (list, tuple)) or type(v).__name__ == "array":
        return [plain(x) for x in v]
    return v


def all_params(node, exclude=()) -> dict:
    """Every declared parameter except ROS built-ins and ``exclude``: flat dotted names."""
    skip = set(exclude) | ROS_BUILTIN_PARAMS | HELPER_PARAMS
    if type(node).__name__ == "Estimator":        # the EKF's keys: read-only descriptors
        describe_core(node, [n for n in node._parameters if n not in skip], _estimator_spec)
    out = {}
    for name in node._parameters:  # rclpy has no public "list all declared" accessor
        if name in skip or name.startswith("qos_overrides."):
            continue
        v = param_value(node, name)
        if v is not None:
            out[name] = v
    return out


def _estimator_spec(name: str):
    from .. import params

    if name.startswith("plant."):
        return params.by_name(params.PLANT_ACTUATOR).get(name[len("plant."):])
    return params.by_name(params.ESTIMATOR).get(name.split(".", 1)[0])


def warn_unapplied_sections(node, argv) -> None:
    """rcl applies a ``estimator:`` section only to a node in the root namespace; in a
    namespace it silently ignores it. Warn so the user writes ``/**/estimator:``. Also warn
    about sections that name no fdi_ros node at all (misspelt: silently ignored too)."""
    ns = node.get_namespace()
    files = []
    argv = list(argv or [])
    for i, a in enumerate(argv):
        if a == "--params-file" and i + 1 < len(argv):
            files.append(argv[i + 1])
    for f in files:
        try:
            doc = yaml.safe_load(Path(f).read_text())
        except Exception:
            continue
        from ..paramfile import NODE_NAMES, unknown_sections

        bad = unknown_sections(doc, NODE_NAMES + (node.get_name(),))
        if bad:   # a misspelt section (estimatr:) is silently ignored by rcl
            node.get_logger().warning(
                f"parameter file {f}: section(s) {bad} name no fdi_ros node "
                f"({', '.join(NODE_NAMES[:3])}); their values are not used (misspelt?)")
        if ns in ("", "/"):
            continue
        if isinstance(doc, dict) and node.get_name() in doc:
            node.get_logger().warning(
                f"parameter file {f}: section '{node.get_name()}:' does not apply to "
                f"{node.get_fully_qualified_name()} (rcl matches it only in the root namespace); "
                f"write '/**/{node.get_name()}:' to apply it in every namespace")


def load_preset(kind: str, preset: str, section: str) -> dict:
    """Values of the shipped (or given) parameter file ``preset`` for node ``section``."""
    from ..paramfile import ParamFileError, config_path, load_params

    try:
        path = config_path(preset)
    except FileNotFoundError as e:
        raise StartupError(f"{kind}: {e}") from None
    try:
        return load_params(path, section)
    except ParamFileError as e:
        raise StartupError(f"{kind}: {e}") from None


# ----------------------------------------------------------------------------- time
def stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_stamp(t_ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


# ----------------------------------------------------------------------------- diagnostics
def level_bytes(level: int) -> bytes:
    """diagnostic_msgs levels are byte fields: a plain int is serialised as garbage."""
    return bytes([int(level)])


def level_int(level) -> int:
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)


def fnum(x) -> str:
    """A float as a KeyValue string that parses back to the same float (nan/inf included)."""
    return repr(float(x))


def key_values(pairs):
    from diagnostic_msgs.msg import KeyValue

    return [KeyValue(key=str(k), value=v if isinstance(v, str) else fnum(v)) for k, v in pairs]


def status_prefix(node) -> str:
    """Status-name prefix: the node's fully qualified name without the leading slash, so
    ``detector`` in the root namespace and ``left_arm/detector`` under ``/left_arm``: namespaced
    sets of nodes share ``/diagnostics`` without their statuses colliding."""
    return node.get_fully_qualified_name().lstrip("/")


# ----------------------------------------------------------------------------- estimates
ESTIMATE_STATUS = "estimate"


_EST_KEYS: dict = {}


def _estimate_keys(names, outs):
    """The fixed keys of an estimate with these state/parameter and output names (cached)."""
    k = (tuple(names), tuple(outs))
    keys = _EST_KEYS.get(k)
    if keys is None:
        keys = ([(n, n + ".sigma") for n in k[0]],
                [(o + ".innovation", o + ".innovation_sigma") for o in k[1]],
                [f"S.{oi}.{oj}" for oi in k[1] for oj in k[1]])
        if len(_EST_KEYS) > 64:
            _EST_KEYS.clear()
        _EST_KEYS[k] = keys
    return keys


def estimate_pairs(result, epoch_ns: int = 0):
    """The KeyValues of an estimate as ``[(key, value string)]`` (see module doc); shared by
    :func:`encode_estimate` and the estimator's raw-CDR path (``nodes.cdr``). Values are
    ``repr`` of Python floats (``fnum``; the arrays via ``tolist``, the same floats)."""
    mean_keys, inn_keys, s_keys = _estimate_keys(result.names, result.output_names)
    pairs = []
    ap = pairs.append
    for (kn, ks), m, s in zip(mean_keys, np.asarray(result.z, float).tolist(),
                              np.asarray(result.sigma, float).tolist()):
        ap((kn, repr(m)))
        ap((ks, repr(s)))
    S = np.asarray(result.S, float)
    Sl = S.ravel().tolist()
    inn = np.asarray(result.innovation, float).tolist()
    ny = len(inn_keys)
    for i, (ki, ks) in enumerate(inn_keys):
        ap((ki, repr(inn[i])))
        ap((ks, repr(math.sqrt(max(Sl[i * ny + i], 0.0)))))
    for k, v in zip(s_keys, Sl):
        ap((k, repr(v)))
    ap(("nis", fnum(result.nis)))
    # filter time (s since the first measurement after the last reset) and that origin's
    # stamp: the detector decides on this time base, exactly as the offline evaluation
    ap(("time", fnum(result.t)))
    ap(("epoch_ns", str(int(epoch_ns))))
    ap(("reset", "1" if result.reset else "0"))
    ap(("guard_tripped", "1" if result.guard_tripped else "0"))
    return pairs


def encode_estimate(stamp, result, hardware_id: str, message: str = "", epoch_ns: int = 0):
    """A :class:`~fdi_ros.estimation.ekf.StepResult` as a DiagnosticArray (see module doc)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    st = DiagnosticStatus(level=DiagnosticStatus.OK, name=ESTIMATE_STATUS,
                          hardware_id=hardware_id, message=message or "estimate",
                          values=key_values(estimate_pairs(result, epoch_ns)))
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = [st]
    return msg


def encode_estimate_cdr(sec: int, nanosec: int, result, hardware_id: str, message: str = "",
                        epoch_ns: int = 0) -> bytes:
    """The CDR bytes of :func:`encode_estimate`'s message (``Publisher.publish(bytes)``)."""
    from .cdr import encode_array

    return encode_array(sec, nanosec, [(0, ESTIMATE_STATUS, message or "estimate", hardware_id,
                                        estimate_pairs(result, epoch_ns))])


def decode_estimate(msg):
    """DiagnosticArray → (stamp_ns, {name: (mean, σ)}, nis, reset, time, epoch_ns) or None if
    the array holds no estimate. ``time`` falls back to the stamp in seconds, ``epoch_ns`` to 0."""
    for st in msg.status:
        if st.name == ESTIMATE_STATUS or st.name.endswith(": " + ESTIMATE_STATUS):
            break
    else:
        return None
    return decode_estimate_values(stamp_ns(msg.header.stamp), {kv.key: kv.value for kv in st.values})


def decode_estimate_cdr(buf):
    """:func:`decode_estimate` of the CDR bytes of the message; ``False`` if they do not
    parse (the caller deserialises with rclpy), ``None`` if the array holds no estimate."""
    from .cdr import parse_array

    arr = parse_array(buf)
    if arr is None:
        return False
    sec, nsec, statuses = arr
    for st in statuses:
        name = st[1]
        if name == ESTIMATE_STATUS or name.endswith(": " + ESTIMATE_STATUS):
            return decode_estimate_values(sec * 1_000_000_000 + nsec, st[4])
    return None


def decoded_estimate(sec: int, nanosec: int, result, epoch_ns: int = 0):
    """What :func:`decode_estimate_cdr` returns for the bytes of
    :func:`encode_estimate_cdr` ``(sec, nanosec, result, …, epoch_ns)``, straight from the
    result (the composed pair's intra-process handoff: no encoding and parsing before the
    detector decides). The values are the floats the text round-trips to (``repr``), so the
    decisions are bit for bit those on the message (tested)."""
    est = dict(zip(result.names, zip(np.asarray(result.z, float).tolist(),
                                     np.asarray(result.sigma, float).tolist())))
    return (int(sec) * 1_000_000_000 + int(nanosec), est, float(result.nis), bool(result.reset),
            float(result.t), int(epoch_ns))


def decode_estimate_values(st: int, vals: dict):
    """The decoded estimate of a stamp [ns] and the status's ``{key: value}``."""
    est = {}
    for k, v in vals.items():
        if k.endswith(".sigma"):
            base = k[: -len(".sigma")]
            if base in vals:
                est[base] = (_f(vals[base]), _f(v))
    nis = _f(vals.get("nis", "nan"))
    t = _f(vals["time"]) if "time" in vals else st / 1e9
    try:
        epoch = int(vals.get("epoch_ns", "0"))
    except ValueError:
        epoch = 0
    return st, est, nis, vals.get("reset") == "1", t, epoch


def _f(s: str) -> float:
    try:
        return float(s)
    except (TypeError, ValueError):
        return math.nan


# ----------------------------------------------------------------------------- inputs, reset
class NodeMonitor:
    """The input and reset side of a node's health, as its own statuses on ``/diagnostics``
    (stamped with the node clock):

    - ``"<node>: input"``: WARN with the reason when a subscribed input topic has publishers
      whose QoS does not match (counted from the graph: publishers of the topic minus those
      matched; the incompatible-QoS event names the policy) or when no message arrived on it
      for ``input_timeout`` seconds since start or the last one; OK otherwise. Values per
      topic: ``<topic>.messages``, ``.publishers``, ``.incompatible_publishers``,
      ``.reliability``, ``.silent_s``. Published the diagnostic_updater way
      (:class:`~fdi_ros.status_throttle.StatusThrottle`): every ``diagnostics_period``
      (steady clock) with the worst level since the previous periodic publication, and at
      once on a level change. The inputs are checked every ``check_period`` (a quarter of
      the shorter of ``diagnostics_period`` and ``input_timeout``, at most 0.25 s), at once
      on an incompatible-QoS event and on the first message after a silence.
    - ``"<node>: reset"`` once a ``~/reset`` call was made (:func:`reset_service`): the
      latest call (accepted or refused by ``allow_reset``), published at once and then
      every period, with the counters ``resets`` and ``refused``.

    One per node (:meth:`of`), created by the first :func:`input_subscription` or
    :func:`reset_service`."""

    def __init__(self, node):
        import time as _time

        from rclpy.clock import Clock, ClockType

        self.node = node
        self.topics = {}                  # topic -> dict(sub, n, last, incompatible, policy)
        self.t0 = _time.monotonic()
        self.timeout = float(declare(node, "input_timeout", 5.0))
        if not (self.timeout > 0 and math.isfinite(self.timeout)):
            raise StartupError(f"parameter 'input_timeout': must be a number > 0 (seconds), "
                               f"got {self.timeout!r}")
        topic = param_value(node, "diagnostics_topic", "/diagnostics") or "/diagnostics"
        period = param_value(node, "diagnostics_period", 1.0)
        if isinstance(period, bool) or not isinstance(period, (int, float)) or not period > 0:
            period = 1.0
        self._topic = topic
        self.pub = None                   # the node's own diag_pub when it has one (publish)
        self.reset_status = None          # (level, message, values) of the latest reset call
        self.resets = self.refused = 0
        from ..status_throttle import StatusThrottle

        self.throttle = StatusThrottle(float(period))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.check_period = min(0.25, min(float(period), self.timeout) / 4)
        self.timer = node.create_timer(float(period), self.publish, clock=steady)
        self.check_timer = node.create_timer(self.check_period, self.check, clock=steady)

    @classmethod
    def of(cls, node) -> "NodeMonitor":
        mon = node.__dict__.get("_fdi_monitor")
        if mon is None:
            mon = node.__dict__["_fdi_monitor"] = cls(node)
        return mon

    # ------------------------------------------------------------ inputs
    def wrap(self, topic: str, callback):
        import inspect
        import time as _time

        st = self.topics.setdefault(topic, dict(n=0, last=None, policy="", sub=None, silent_flag=False))
        mono = _time.monotonic
        try:
            two = len(inspect.signature(callback).parameters) == 2
        except (TypeError, ValueError):
            two = False
        check = self.check
        if two:
            def cb(msg, info):
                st["n"] += 1
                st["last"] = mono()
                callback(msg, info)
                if st["silent_flag"]:     # the first message after a silence: OK at once
                    check()
        else:
            def cb(msg):
                st["n"] += 1
                st["last"] = mono()
                callback(msg)
                if st["silent_flag"]:
                    check()
        return cb

    def on_incompatible(self, topic: str, event) -> None:
        from rclpy.qos import QoSPolicyKind

        try:
            pol = QoSPolicyKind(event.last_policy_kind).name.lower()
        except Exception:
            pol = str(getattr(event, "last_policy_kind", "?"))
        st = self.topics.setdefault(topic, dict(n=0, last=None, policy="", sub=None, silent_flag=False))
        st["policy"] = pol
        self.node.get_logger().warning(
            f"{topic}: a publisher with incompatible QoS ({pol}) is not received: "
            f"{self._fix(topic, pol)}")
        self.check()                      # WARN at once

    def _fix(self, topic, pol) -> str:
        name = self.topics[topic]["sub"].topic_name if self.topics[topic]["sub"] is not None else topic
        if pol in ("reliability", ""):
            return (f"run this node with -p qos_overrides.{name}.subscription.reliability:=best_effort "
                    f"(matches best-effort and reliable publishers)")
        return f"set qos_overrides.{name}.subscription.{pol} to match the publisher"

    def problems(self):
        """[(topic, reason)] of the inputs now (incompatible publishers, silence)."""
        import time as _time

        out = []
        now = _time.monotonic()
        for topic, st in self.topics.items():
            sub = st["sub"]
            if sub is None:
                continue
            try:
                name = sub.topic_name
            except Exception:     # destroyed (replaced): not watched any more
                continue
            try:
                matched = sub.get_publisher_count()
                total = self.node.count_publishers(name)
            except Exception:
                matched = total = 0
            st["publishers"], st["incompatible"] = matched, max(0, total - matched)
            if st["incompatible"]:
                out.append((topic, f"{st['incompatible']} publisher(s) of {name} with incompatible "
                                   f"QoS ({st['policy'] or 'reliability'}) not received: "
                                   f"{self._fix(topic, st['policy'])}"))
            silent = now - (st["last"] if st["last"] is not None else self.t0)
            st["silent"] = silent
            st["silent_flag"] = silent >= self.timeout
            if silent >= self.timeout:
                what = "since start" if st["last"] is None else "since the last one"
                out.append((topic, f"no message on {name} for {silent:.1f} s {what} "
                                   f"({matched} publisher(s) matched)"))
        return out

    # ------------------------------------------------------------ reset
    def reset_event(self, accepted: bool, text: str) -> None:
        if accepted:
            self.resets += 1
        else:
            self.refused += 1
        self.reset_status = (0 if accepted else 1, text)
        self.publish(only_reset=True)

    # ------------------------------------------------------------ publishing
    def _input_sample(self):
        """(level, message, values) of the inputs now."""
        from diagnostic_msgs.msg import DiagnosticStatus

        probs = self.problems()
        pairs = []
        for topic, st in self.topics.items():
            rel = "?"
            if "silent" not in st:
                continue              # not watched (destroyed)
            if st["sub"] is not None:
                try:
                    rel = st["sub"].qos_profile.reliability.name.lower()
                except Exception:
                    pass
            pairs += [(f"{topic}.messages", str(st["n"])),
                      (f"{topic}.publishers", str(st.get("publishers", 0))),
                      (f"{topic}.incompatible_publishers", str(st.get("incompatible", 0))),
                      (f"{topic}.reliability", rel), (f"{topic}.silent_s", st.get("silent", math.nan))]
        lv = DiagnosticStatus.WARN[0] if probs else DiagnosticStatus.OK[0]
        msg = "; ".join(r for _, r in probs) if probs else "inputs received"
        return lv, msg, pairs + [("input_timeout", self.timeout)]

    def check(self) -> None:
        """Evaluate the inputs now; publish ``"<node>: input"`` at once if its level changed."""
        if not self.topics:
            return
        lv, msg, pairs = self._input_sample()
        t = self.node.get_clock().now().nanoseconds / 1e9
        if self.throttle.offer("input", lv, t, message=msg, payload=pairs):
            self._send(self._input_status())

    def _input_status(self):
        from diagnostic_msgs.msg import DiagnosticStatus

        lv, msg, episode = self.throttle.report("input")
        pairs = self.throttle.payload("input") + [kv for kv in episode if kv[0] in (
            "level_now", "worst_onset", "worst_end")]
        return DiagnosticStatus(level=level_bytes(lv), name=f"{status_prefix(self.node)}: input",
                                hardware_id=param_value(self.node, "hardware_id", "") or "",
                                message=msg, values=key_values(pairs))

    def _send(self, *sts) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        arr.status = list(sts)
        if self.pub is None:
            self.pub = getattr(self.node, "diag_pub", None) or self.node.create_publisher(
                DiagnosticArray, self._topic, 10)
        self.pub.publish(arr)

    def publish(self, only_reset: bool = False) -> None:
        """The periodic publication (``only_reset``: the reset event, at once): the input
        status's worst level since the previous one, then a new window."""
        from diagnostic_msgs.msg import DiagnosticStatus

        node = self.node
        prefix = status_prefix(node)
        hw = param_value(node, "hardware_id", "") or ""
        sts = []
        if self.topics and not only_reset:
            self.check()
            if "input" in self.throttle:
                sts.append(self._input_status())
                self.throttle.roll()
        if self.reset_status is not None:
            lv, text = self.reset_status
            sts.append(DiagnosticStatus(level=level_bytes(lv), name=f"{prefix}: reset", hardware_id=hw,
                                        message=text, values=key_values(
                                            [("resets", str(self.resets)), ("refused", str(self.refused)),
                                             ("allow_reset", str(param_value(node, "allow_reset", True)).lower())])))
        if sts:
            self._send(*sts)


def input_subscription(node, msg_type, topic: str, callback, qos, raw: bool = False, **kw):
    """``node.create_subscription`` for an input topic, watched by the node's
    :class:`NodeMonitor`: its QoS (``qos``, reliable keep-last as before) is overridable with
    rclpy's standard parameters ``qos_overrides./<topic>.subscription.{reliability,depth,
    history}`` (e.g. ``best_effort``, which matches best-effort and reliable publishers), an
    incompatible-QoS event is logged with that fix, and ``"<node>: input"`` turns WARN with
    the reason while a publisher does not match or no message came for ``input_timeout``."""
    import copy

    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.qos_overriding_options import QoSOverridingOptions

    # rclpy applies the overrides to the profile in place: a profile shared by several
    # entities would carry one topic's override to the others (the command subscription
    # turned best-effort with the measurement topic's override)
    qos = copy.copy(qos)
    mon = NodeMonitor.of(node)
    events = SubscriptionEventCallbacks(incompatible_qos=lambda ev: mon.on_incompatible(topic, ev))
    sub = node.create_subscription(msg_type, topic, mon.wrap(topic, callback), qos, raw=raw,
                                   event_callbacks=events,
                                   qos_overriding_options=QoSOverridingOptions.with_default_policies(),
                                   **kw)
    mon.topics[topic]["sub"] = sub
    return sub


def reset_service(node, callback, name: str = "~/reset"):
    """The node's ``~/reset`` (``std_srvs/Trigger``) behind the read-only ``allow_reset``
    switch (false: every call is refused with the reason). Every call, accepted or refused,
    is logged and published at once as ``"<node>: reset"`` on /diagnostics
    (:class:`NodeMonitor`); ``callback(request, response)`` does the reset."""
    from std_srvs.srv import Trigger

    allow = declare(node, "allow_reset", True)
    if not isinstance(allow, bool):
        raise StartupError(f"parameter 'allow_reset': must be true or false, got {allow!r}")
    mon = NodeMonitor.of(node)

    def on_call(request, response):
        stamp = node.get_clock().now().nanoseconds / 1e9
        if not allow:
            response.success = False
            response.message = "reset refused: parameter allow_reset is false"
            node.get_logger().warning(f"~/reset call refused at {stamp:.3f} s (allow_reset is false)")
            mon.reset_event(False, f"reset refused at t={stamp:.3f} s (allow_reset false)")
            return response
        response = callback(request, response)
        node.get_logger().warning(f"~/reset called at {stamp:.3f} s: {response.message}")
        mon.reset_event(True, f"reset by a ~/reset call at t={stamp:.3f} s: {response.message}")
        return response

    return node.create_service(Trigger, name, on_call)
