"""The umbrella command ``fdi``: one entry point for the nodes and the offline tools.

``fdi <command> [args…]`` imports ``fdi_ros.tools.<command>`` (offline tools, ROS-free)
or ``fdi_ros.nodes.<command>`` (ROS nodes) and calls its ``main(argv)``; ``--ros-args …``
is passed through untouched to the nodes. A missing dependency, an unreadable or unwritable
file and any unexpected exception end as one line on stderr (exit 2, or 1 for an internal
error; ``FDI_TRACEBACK=1`` re-raises it), never a traceback.
"""
from __future__ import annotations

import importlib
import os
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
    "identify": ("tools", "identify", "identify your actuator's model and noise from fault-free bags"),
    "rotor": ("tools", "rotor", "rotor-bearing model: modes, study, bags"),
    "warm": ("tools", "warm", "compile the numba kernels once (done by .ci/setup-venv.sh)"),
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
    prog = f"fdi {cmd}"
    try:
        module = importlib.import_module(f"fdi_ros.{pkg}.{mod}")
        rc = module.main(rest)
    except ModuleNotFoundError as e:
        # a missing runtime dependency (rosbags, rclpy, matplotlib, ...): say which one
        name = (e.name or str(e)).split(".")[0]
        print(f"{prog}: error: the Python package {name!r} is not installed "
              f"({_INSTALL_HINT.get(name, f'pip install {name}')})", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except OSError as e:   # a file the command reads or writes
        where = f" {e.filename}" if getattr(e, "filename", None) else ""
        print(f"{prog}: error: cannot access{where}: {e.strerror or e}", file=sys.stderr)
        return 2
    except Exception as e:
        # last resort: a bug, or bad input no check caught; one line, the traceback on request
        if os.environ.get("FDI_TRACEBACK"):
            raise
        msg = " ".join(str(e).split()) or "(no message)"
        print(f"{prog}: internal error: {type(e).__name__}: {msg} "
              f"(FDI_TRACEBACK=1 shows the traceback; please report it)", file=sys.stderr)
        return 1
    return int(rc or 0)


#: how to install the runtime dependencies a command may miss (package.xml has their keys)
_INSTALL_HINT = {
    "rclpy": "pip install ros-jazzy-rclpy ros-jazzy-common-interfaces ros-jazzy-rmw-fastrtps-cpp",
    "rosbags": "pip install rosbags",
    "mcap": "pip install mcap",
    "yaml": "pip install pyyaml",
    "matplotlib": "pip install matplotlib",
    "numba": "pip install numba, or use backend numpy",
    "filterpy": "the benchmark extras: pip install -e .[bench]",
}


if __name__ == "__main__":
    sys.exit(main())
