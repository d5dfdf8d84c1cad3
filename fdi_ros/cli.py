"""The umbrella command ``fdi``: one entry point for the nodes and the offline tools.

``fdi <command> [args…]`` imports ``fdi_ros.tools.<command>`` (offline tools, ROS-free)
or ``fdi_ros.nodes.<command>`` (ROS nodes) and calls its ``main(argv)``; ``--ros-args …``
is passed through untouched to the nodes.
"""
from __future__ import annotations

import importlib
import sys

COMMANDS = {
    # ROS nodes and the monitor (fdi_ros.nodes)
    "replay": ("nodes", "replay", "publish a bag's messages at their recorded times"),
    "estimator": ("nodes", "estimator", "EKF parameter estimator node"),
    "detector": ("nodes", "detector", "fault detector node publishing /diagnostics"),
    "pair": ("nodes", "pair", "estimator + detector composed in one process (one executor)"),
    "fleet": ("nodes", "fleet", "N actuators from one JointState stream in one process"),
    "monitor": ("nodes", "monitor", "replay a bag through estimator and detector and print diagnostics"),
    # offline tools (fdi_ros.tools)
    "eval": ("tools", "eval", "evaluate estimator + detector on bags (offline)"),
    "make-bags": ("tools", "make_bags", "simulate the benchmark data sets and write bags"),
    "calibrate": ("tools", "calibrate", "calibrate detector thresholds on fault-free runs"),
    "rotor": ("tools", "rotor", "rotor-bearing model: modes, study, bags"),
    "bench": ("tools", "bench", "throughput and pipeline benchmarks"),
}


def usage() -> str:
    lines = ["usage: fdi <command> [args...]", "", "commands:"]
    for name, (_, _, helptext) in COMMANDS.items():
        lines.append(f"  {name:<10} {helptext}")
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    cmd, rest = argv[0], argv[1:]
    if cmd not in COMMANDS:
        print(f"fdi: unknown command {cmd!r}\n\n{usage()}", file=sys.stderr)
        return 2
    pkg, mod, _ = COMMANDS[cmd]
    module = importlib.import_module(f"fdi_ros.{pkg}.{mod}")
    rc = module.main(rest)
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
