"""The composed ``pair``: the estimator node and the detector node in one process, one executor.

What loading both components into one container is for C++ users: the two node classes of
``estimator.py`` and ``detector.py`` (``_node_class()``, unchanged) are constructed in the
same rclpy context (one DDS participant) and spun together by the lean executor
(``spin_lean`` over both nodes; ``executor:=single``: rclpy's SingleThreadedExecutor with both
added). ``fdi/estimate`` still goes through DDS (rclpy has no intra-process transport), but
within one participant and one thread: the detector's callback runs in the next turn of the
same loop instead of after a wake of another process.

Parameters: each node reads its own section of the parameter file by node name
(``/**/estimator:``, ``/**/detector:``); ``-p k:=v`` applies to both, as rcl does for
every node of a process (``-p estimator:k:=v``: that node only, matched in the root
namespace). ``-r __ns:=/left_arm`` moves both; ``-r __node:=`` would give both one name and
is refused (``-r estimator:__node:=<name>`` renames one).
``sched_priority``, ``cpu_affinity`` and ``executor`` hold for the whole process and are
applied once, after both nodes exist: a value given (other than the default) in only one
section applies to the process; two different non-default values are a start-up error.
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
