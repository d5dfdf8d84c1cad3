"""The composed ``pair``: the estimator node and the detector node in one process, one executor.

What loading both components into one container is for C++ users: the two node classes of
``estimator.py`` and ``detector.py`` (``_node_class()``, unchanged) are constructed in the
same rclpy context (one DDS participant) and spun together by the lean executor
(``spin_lean`` over both nodes; ``executor:=single``: rclpy's SingleThreadedExecutor with both
added).

Intra-process handoff (``intra_process``, default true; what rclcpp's intra-process comms do
for composed C++ nodes, which rclpy lacks): when the detector's ``estimate_topic`` resolves to
the estimator's (the same fully qualified name, after namespace and remapping; otherwise a
line in the log and DDS as before), the estimator hands each estimate it publishes to the
detector in the same callback, before encoding and publishing it: the detector decides on
the step's result (``_common.decoded_estimate``: the values its message round-trips to, so
bit for bit what it would decide on the message) and publishes ``/diagnostics``, then
``fdi/estimate`` is published over DDS unchanged for every other subscriber. The detector's
DDS subscription stays, so estimates of other publishers on the topic are still handled; the
copies of its own process's estimates are recognised by their bytes and skipped
(``_common.LocalCopies``: rclpy 7.1 gives no publisher GID in the message info and does not
expose rcl's ``ignore_local_publications``; a byte-identical estimate from a duplicate
estimator cannot be told apart). The estimator's status reports ``intra_process`` (on, or
off and why) and the counters ``intra_process_handed`` / ``_copies_skipped`` /
``_copies_lost``. ``-p intra_process:=false``: the detector takes the estimates over DDS
only (within one participant and one thread: its callback runs in the next turn of the same
loop). Bad input is the estimator's business and unchanged: only what it publishes is handed
over.

Parameters: each node reads its own section of the parameter file by node name
(``/**/estimator:``, ``/**/detector:``); ``-p k:=v`` applies to both, as rcl does for
every node of a process (``-p estimator:k:=v``: that node only, matched in the root
namespace). ``-r __ns:=/left_arm`` moves both; ``-r __node:=`` would give both one name and
is refused (``-r estimator:__node:=<name>`` renames one).
``sched_priority``, ``cpu_affinity``, ``executor`` and ``intra_process`` hold for the whole
process and are applied once, after both nodes exist: a value given (other than the default)
in only one section applies to the process; two different non-default values are a start-up
error. (The standalone nodes declare ``intra_process`` too, so one file serves both set-ups,
and ignore it.)
Start-up errors of either node give the standalone node's one line (``estimator: error: …``
/ ``detector: error: …``) and exit code 2.

``ros2 run fdi_ros pair --ros-args --params-file f.yaml`` or ``fdi pair --ros-args …``.
"""
from __future__ import annotations

import sys

from ._common import (PAIR_PARAMS, SCHED_PARAMS, StartupError, _one_line, apply_sched,
                      deferred_sched, run_node)

PROG = "pair"


def process_sched(nodes) -> dict:
    """The process-wide ``sched_priority``/``cpu_affinity``/``executor``/``intra_process`` of
    the nodes' (checked) parameters: the value they agree on, or the one non-default value;
    StartupError if two nodes set different non-default values."""
    out = {}
    for k, default in {**SCHED_PARAMS, **PAIR_PARAMS}.items():
        vals = [(n.get_name(), n.p[k]) for n in nodes]
        given = [(name, v) for name, v in vals if v != default]
        if len({repr(v) for _, v in given}) > 1:
            raise StartupError(
                f"parameter '{k}': " + " and ".join(f"{name} {v!r}" for name, v in given)
                + f" differ; it applies to the whole process: give it in one section, the same "
                  f"value in both, or -p {k}:=<value> for both", prog=PROG)
        out[k] = given[0][1] if given else default
    return out


def link(est, det) -> str:
    """Connect the estimator's output to the detector in the process when the detector's
    estimate topic is the estimator's (fully qualified, after remapping); returns the state
    in words (the estimator reports it in its status as ``intra_process``)."""
    a, b = est.pub.topic_name, det.sub.topic_name
    if a != b:
        est.local_state = f"off (the detector reads {b}, the estimator publishes {a}): over DDS"
    else:
        est.local = det.take_local()
        est.local_copies = det.copies
        est.local_state = f"on ({a} to {det.get_fully_qualified_name()} in the process, and over DDS)"
    return est.local_state


def build(argv):
    """Both nodes, their scheduling applied once; a list for ``run_node``."""
    from . import detector, estimator

    nodes = []
    try:
        with deferred_sched():
            for mod in (estimator, detector):
                try:
                    nodes.append(mod._node_class()(argv))
                except StartupError as e:
                    raise StartupError(str(e), prog=e.prog or mod.PROG) from None
                except ValueError as e:   # rclpy refusing a parameter value
                    raise StartupError(_one_line(e), prog=mod.PROG) from None
        if nodes[0].get_fully_qualified_name() == nodes[1].get_fully_qualified_name():
            raise StartupError(f"both nodes are named {nodes[0].get_fully_qualified_name()}: "
                               f"'-r __node:=' renames every node of the process; rename one "
                               f"with -r estimator:__node:=<name> / -r detector:__node:=<name>",
                               prog=PROG)
        p = process_sched(nodes)
        if p["intra_process"]:
            handoff = link(*nodes)
        else:
            handoff = nodes[0].local_state = "off (intra_process false): over DDS"
        sched = apply_sched(p["sched_priority"], p["cpu_affinity"], nodes[0].get_logger())
        for n in nodes:                     # what the statuses report, and how run_node spins
            n.sched = sched
            n.executor_kind = p["executor"]
        nodes[0].get_logger().info(
            f"composed pair: {nodes[0].get_fully_qualified_name()} + "
            f"{nodes[1].get_fully_qualified_name()} in one process, executor {p['executor']}, {sched}; "
            f"intra-process handoff {handoff}")
    except BaseException:
        for n in nodes:
            try:
                n.destroy_node()
            except Exception:
                pass
        raise
    return nodes


def main(args=None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    return run_node(PROG, argv, lambda: build(argv))


if __name__ == "__main__":
    sys.exit(main())
