"""``fdi monitor [BAG]``: replay a bag through the estimator and detector nodes, live.

Starts ``estimator`` and ``detector`` as subprocesses (parameter files from ``config/``:
``--estimator`` preset, ``--detector`` thresholds, default ``detector_<preset>``), an
in-process ``/diagnostics`` listener, then ``replay`` (waiting until the estimator is
subscribed). It prints every change of a detector status as it arrives — time from the
first measurement, fault, level, estimate, threshold — and at the end a summary per fault
(alarm intervals, first alarm against the bag's true fault window) and whether the ROS
result equals the offline reference sample for sample. Exits 0 when the pipeline ran to the
end of the bag, 1 otherwise.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


def _find_config(name: str, fallbacks=()):
    from ..paramfile import config_path

    for n in (name, *fallbacks):
        try:
            return config_path(n)
        except FileNotFoundError:
            continue
    return None


def _default_bag():
    from ..paramfile import bag_path

    for n in ("set4", "set3"):
        try:
            return bag_path(n)
        except FileNotFoundError:
            continue
    return None


def _inputs(a):
    """(bag, estimator file, detector file) from the arguments, or an error text."""
    from ..paramfile import bag_path

    if a.bag:
        bag = Path(a.bag)
        if not bag.exists():
            try:
                bag = bag_path(a.bag)
            except FileNotFoundError:
                return f"bag {a.bag} does not exist"
    else:
        bag = _default_bag()
        if bag is None:
            return "no shipped bag found (run 'fdi make-bags'); give a BAG"
    est_file = _find_config(a.estimator, () if a.estimator != "ekf_nl" else ("ekf_nl_seed",))
    if est_file is None:
        return f"no estimator parameter file {a.estimator!r} in config/"
    preset = Path(est_file).stem
    if a.detector:
        det_file = _find_config(a.detector)
    else:
        det_file = _find_config(f"detector_{preset}", (f"detector_{preset.replace('_seed', '')}",))
        if det_file is None:
            cands = sorted(Path(est_file).parent.glob("detector_*.yaml"))
            det_file = cands[0] if cands else None
    if det_file is None:
        return f"no detector parameter file for {preset} (run 'fdi calibrate' or give --detector)"
    return bag, est_file, det_file


def _summary(seq: dict, stamps: list, data, first: int, wall: float) -> None:
    """Print the alarm intervals of the live run against the bag's true fault windows."""
    from .reference import alarm_intervals

    print(f"summary ({len(seq)}/{len(stamps)} samples diagnosed, {wall:.1f} s wall):")
    ordered = sorted(seq.items())
    iv = alarm_intervals(ordered)
    windows = data.fault_windows()
    key_of = {"actuator current": "actuator_current", "position sensor": "position_sensor"}
    for label in sorted(iv):
        runs = ", ".join(f"{(s0 - first) / 1e9:.2f}-{(s1 - first) / 1e9:.2f} s" for s0, s1 in iv[label]) or "none"
        w = windows.get(key_of.get(label, label))
        extra = ""
        if w:
            hits = [s0 for s0, s1 in iv[label] if (s1 - first) / 1e9 >= w[0]]
            extra = (f"; true fault {w[0]:.2f}-{w[1]:.2f} s, first alarm after onset "
                     f"{(hits[0] - first) / 1e9 - w[0]:+.2f} s" if hits else
                     f"; true fault {w[0]:.2f}-{w[1]:.2f} s, not detected")
        else:
            extra = "; no true fault in this bag"
        print(f"  {label:<16} alarms: {runs}{extra}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="fdi monitor", description=__doc__.splitlines()[0])
    ap.add_argument("bag", nargs="?", help="bag directory or shipped set name (default: set4, else set3)")
    ap.add_argument("--estimator", default="ekf_nl", help="estimator preset or parameter file (default ekf_nl)")
    ap.add_argument("--detector", default=None, help="detector parameter file (default detector_<preset>)")
    ap.add_argument("--rate", type=float, default=1.0, help="replay rate, 1.0 = real time")
    ap.add_argument("--namespace", default="", help="run the nodes under this namespace")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for start-up and results")
    ap.add_argument("--no-check", action="store_true", help="skip the comparison with the offline reference")
    a = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    def fail(msg):
        print(f"fdi monitor: error: {msg}", file=sys.stderr)
        return 1

    if not (a.rate > 0 and math.isfinite(a.rate)):
        return fail(f"--rate must be a positive number, got {a.rate}")
    from ..bagio.actuator_bag import BagError, read_actuator_bag
    from ..paramfile import ParamFileError, load_params

    found = _inputs(a)
    if isinstance(found, str):
        return fail(found)
    bag, est_file, det_file = found
    try:
        data = read_actuator_bag(bag)
        est_params = load_params(est_file, "estimator")
        det_params = load_params(det_file, "detector")
    except (BagError, ParamFileError) as e:
        return fail(str(e))
    stamps = [int(s) for s in data.t0_ns + (data.t * 1e9).round().astype("int64")]
    first, last_stamp = stamps[0], stamps[-1]

    from .harness import Listener, NodeProcess, status_values, write_params_file
    from ._common import level_int

    ns = a.namespace.strip("/")
    prefix = (ns + "/" if ns else "") + "detector: "
    ros_ns = ["-r", f"__ns:=/{ns}"] if ns else []
    tmp = tempfile.TemporaryDirectory(prefix="fdi_monitor_")
    pfile = write_params_file(Path(tmp.name) / "params.yaml",
                              {"estimator": dict(est_params, diagnostics_period=0.2),
                               "detector": det_params})
    print(f"fdi monitor: bag {bag} ({len(stamps)} samples, {data.t[-1]:.2f} s), estimator "
          f"{est_file.name}, detector {Path(det_file).name}, rate {a.rate:g}x")
    procs = []
    listener = None
    t_start = time.monotonic()
    try:
        listener = Listener(name="fdi_monitor", status_topics=[(ns + "/" if ns else "") + "fdi/status"])
        procs.append(NodeProcess("estimator", ["--params-file", str(pfile)] + ros_ns, log_dir=tmp.name))
        procs.append(NodeProcess("detector", ["--params-file", str(pfile)] + ros_ns, log_dir=tmp.name))

        def dead():
            return [p for p in procs if p.poll() is not None]

        def ready():
            if dead():
                return True
            if listener.diag_sub.get_publisher_count() < 2:
                return False
            for _, _, s in listener.statuses((ns + "/" if ns else "") + "estimator: filter"):
                if int(status_values(s).get("estimate_subscribers", "0")) >= 1:
                    return True
            return False

        try:
            listener.wait_for(ready, a.timeout, "the estimator and detector to start")
        except TimeoutError as e:
            return fail(str(e))
        if dead():
            p = dead()[0]
            return fail(f"{p.node} exited with code {p.poll()}:\n{p.output().strip()}")
        mark = len(listener.decisions)
        replay = NodeProcess("replay", ["-p", f"bag:={bag}", "-p", f"rate:={float(a.rate)}",
                                        "-p", "wait_for_subscribers:=1", "-p", "progress_period:=0.0"]
                             + ros_ns, log_dir=tmp.name)
        procs.append(replay)
        levels: dict = {}
        seq: dict = {}
        seen = [0]
        n_arrays = [mark]

        def consume():
            n_arrays[0] = len(listener.decisions)
            new = listener.statuses(prefix, since=mark, source="decisions")
            for arr_t, st, s in new[seen[0]:]:
                lv = level_int(s.level)
                label = s.name[len(prefix):]
                if lv != 3 and st >= first:
                    seq.setdefault(st, {})[label] = lv
                if levels.get(label) != lv:
                    levels[label] = lv
                    v = status_values(s)
                    t = (st - first) / 1e9 if lv != 3 else math.nan
                    when = f"t={t:7.3f} s" if lv != 3 else "t=   --   "
                    thr = float(v.get('threshold', 'nan'))
                    # two-sided σ thresholds are ±C·σ; a baseline rule's is one level (b + C)
                    shown = (f"alarm above {thr:+.4g}" if v.get("rule") == "load_baseline"
                             else f"threshold ±{thr:.4g}")
                    print(f"  {when}  {label:<16} {LEVELS.get(lv, lv):<5}  estimate "
                          f"{float(v.get('estimate', 'nan')):+.4g}  {shown}"
                          f"  ({s.message})", flush=True)
            seen[0] = len(new)
            return last_stamp in seq and len(seq[last_stamp]) >= 1

        deadline = time.monotonic() + a.timeout + data.t[-1] / a.rate
        done = False
        while time.monotonic() < deadline:
            try:
                listener.wait_for(lambda: len(listener.decisions) > n_arrays[0], 0.2, "diagnostics")
            except TimeoutError:
                pass
            if consume():
                done = True
                break
            if replay.poll() not in (None, 0):
                return fail(f"replay exited with code {replay.poll()}:\n{replay.output().strip()}")
            if dead() and any(p is not replay for p in dead()):
                p = [p for p in dead() if p is not replay][0]
                return fail(f"{p.node} exited with code {p.poll()}:\n{p.output().strip()}")
        if not done:
            return fail(f"no diagnostics for the last sample after {a.timeout:g} s")
        from .reference import offline_statuses

        _summary(seq, stamps, data, first, time.monotonic() - t_start)
        if not a.no_check:
            ref = offline_statuses(bag, est_params, det_params)
            lab = {"actuator_current": "actuator current", "position_sensor": "position sensor"}
            ref_seq = {st: {lab.get(f, f): v[0] for f, v in d.items()} for st, d in ref}
            same = ref_seq == dict(seq)
            print(f"  offline reference: {'identical, sample for sample' if same else 'DIFFERENT'}")
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        for p in reversed(procs):
            p.stop()
        if listener is not None:
            listener.close()
        tmp.cleanup()


if __name__ == "__main__":
    sys.exit(main())
