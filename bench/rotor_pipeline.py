"""Rotor node pipeline throughput: replay → estimator (``rotor``) → detector (``rotor_detector``)
as separate processes, a rotor bag (1 s, 2001 samples at 2 kHz) replayed at ``--rate`` × real
time; reports per run the samples the estimator processed and counted missing, the estimates
and detector statuses received by an in-process listener, and the end-to-end rate (stamps
diagnosed by the detector per second of wall time from the first to the last diagnosis).

    .venv/bin/python bench/rotor_pipeline.py [--bag rotor_bearing_drop] [--rate 1.0] [--runs 2]
        [--est-arg publish_every:=4 ...] [--det-arg ...] [--profile DIR]

A benchmark, not a test (the numbers depend on the machine's load; the script prints the
1-minute load average with each run, and the CPU seconds the estimator, the detector and the
replay used for the run, which depend much less on the load). Own ROS domain, LOCALHOST discovery.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _proc_cpu(pid: int) -> float:
    """user + system CPU seconds of a running process (/proc/<pid>/stat), nan if unreadable."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def _children_cpu() -> float:
    import resource
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bag", default="rotor_bearing_drop")
    ap.add_argument("--rate", type=float, nargs="+", default=[1.0])
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--est-arg", action="append", default=[], help="extra -p for the estimator")
    ap.add_argument("--det-arg", action="append", default=[], help="extra -p for the detector")
    ap.add_argument("--replay-arg", action="append", default=[], help="extra -p for the replay")
    ap.add_argument("--watch-estimates", action="store_true",
                    help="also subscribe fdi/estimate (one more subscriber: more load) and report its lag")
    ap.add_argument("--profile", metavar="DIR",
                    help="run estimator and detector under cProfile, write DIR/estimator.prof and "
                         "DIR/detector.prof and print their top functions (slows the nodes)")
    ap.add_argument("--domain", type=int, default=180 + os.getpid() % 40)
    a = ap.parse_args(argv)
    os.environ["ROS_DOMAIN_ID"] = str(a.domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    from fdi_ros.bagio.rotor_bag import read_rotor_bag
    from fdi_ros.nodes.harness import Listener, NodeProcess, status_values
    from fdi_ros.paramfile import bag_path

    bag = bag_path(a.bag)
    n_bag = len(read_rotor_bag(bag).t)
    tmp = Path(tempfile.mkdtemp(prefix="rotor_bench_"))
    est_args = ["-p", "preset:=rotor", "-p", "diagnostics_period:=0.5"]
    for x in a.est_arg:
        est_args += ["-p", x]
    det_args = ["-p", "preset:=rotor_detector"]
    for x in a.det_arg:
        det_args += ["-p", x]
    # /diagnostics only unless --watch-estimates: the estimates go to the detector alone
    lis = Listener(estimate_topics=["fdi/estimate"] if a.watch_estimates else [])
    n_sub = 2 if a.watch_estimates else 1
    prof = {}
    if a.profile:
        Path(a.profile).mkdir(parents=True, exist_ok=True)
        prof = {n: str(Path(a.profile).resolve() / f"{n}.prof") for n in ("estimator", "detector")}
    class Profiled(NodeProcess):
        """A node under cProfile (``--profile``): ``python -m cProfile -o F -m fdi_ros.cli …``."""

        def __init__(self, *args, out=None, **kw):
            self.out = out
            super().__init__(*args, **kw)

        def command(self, node):
            cmd = super().command(node)
            return cmd[:1] + ["-m", "cProfile", "-o", self.out] + cmd[1:] if self.out else cmd

    est = Profiled("estimator", est_args, log_dir=tmp, name="est", out=prof["estimator"] if prof else None)
    det = Profiled("detector", det_args, log_dir=tmp, name="det", out=prof["detector"] if prof else None)
    try:
        def ready():
            for p in (est, det):
                if p.poll() is not None:
                    raise SystemExit(f"node exited:\n{p.output()}")
            return lis.diag_sub.get_publisher_count() >= 2 and any(
                int(status_values(s).get("estimate_subscribers", "0")) >= n_sub
                for _, _, s in lis.statuses("estimator: filter"))
        lis.wait_for(ready, 60, "nodes up")
        topics = "[rotor/displacements, rotor/shaft]"
        for rate in a.rate:
            for run in range(a.runs):
                st0 = lis.statuses("estimator: filter")
                v0 = status_values(st0[-1][2]) if st0 else {}
                mark = len(lis.decisions)
                mark_e = len(lis.estimates.get("fdi/estimate", []))
                cpu0 = {n: _proc_cpu(p.proc.pid) for n, p in (("est", est), ("det", det))}
                ch0 = _children_cpu()
                rp = NodeProcess("replay", ["-p", f"bag:={bag}", "-p", f"rate:={rate}", "-p",
                                            f"topics:={topics}", "-p", "wait_for_subscribers:=1",
                                            "-p", f"wait_topics:={topics}", "-p", "progress_period:=0.0",
                                            *[x for r in a.replay_arg for x in ("-p", r)]],
                                 log_dir=tmp, name=f"replay_{rate}_{run}")
                rp.wait(120)
                cpu_rp = _children_cpu() - ch0
                # the replay's own log stamps (system time) of its first and last publication
                out = rp.output()
                wall_to_mono = time.time() - time.monotonic()
                # (the "finished" line comes after waiting for the acknowledgements)
                t_beg = float(re.search(r"\[(\d+\.\d+)\] \[replay\]: replaying", out).group(1)) - wall_to_mono
                t_end = t_beg + float(re.search(r"replay finished: \d+ messages in ([\d.]+) s", out).group(1))
                # wait until the detector has gone quiet (all queued estimates handled)
                last, t_quiet = -1, time.monotonic()
                while time.monotonic() - t_quiet < 3.0:
                    n = sum(1 for _, _, s in lis.statuses("detector: ", since=mark, source="decisions") if s.level != b"\x03")
                    if n != last:
                        last, t_quiet = n, time.monotonic()
                    time.sleep(0.2)
                stamps, first_err = {}, {}
                for t_arr, st, s in lis.statuses("detector: ", since=mark, source="decisions"):
                    if s.level != b"\x03":
                        stamps.setdefault(st, t_arr)
                    if s.level == b"\x02":
                        f = s.name.split(": ", 1)[1]
                        first_err[f] = min(first_err.get(f, st), st)
                t0_ns = min(stamps) if stamps else 0
                n_diag = len(stamps)
                times = sorted(stamps.values())
                span = times[-1] - times[0] if len(times) > 1 else float("nan")
                time.sleep(0.6)   # one more estimator status
                v1 = status_values(lis.statuses("estimator: filter")[-1][2])
                cpu = {n: _proc_cpu(p.proc.pid) - cpu0[n] for n, p in (("est", est), ("det", det))}
                d = {k: int(v1[k]) - int(v0.get(k, 0)) for k in ("processed", "missing_samples", "gaps")}
                print(f"rate {rate}x run {run}: bag {n_bag} samples ({n_bag / (1.0 / rate):.0f}/s "
                      f"offered); estimator processed {d['processed']}, missing {d['missing_samples']} "
                      f"in {d['gaps']} gaps, compute_ms_mean {float(v1['compute_ms_mean']):.3f}; "
                      f"replay published {t_end - t_beg:.3f} s; {n_diag} stamps diagnosed, the last "
                      f"{times[-1] - t_end:.3f} s after the last publication -> "
                      f"{d['processed'] / (times[-1] - t_beg):.0f} samples/s end to end (processed "
                      f"/ first publication to last diagnosis); "
                      + (f"last estimate {lis.estimates['fdi/estimate'][-1][0] - t_end:.3f} s after the last "
                         f"publication ({len(lis.estimates['fdi/estimate']) - mark_e} estimates); "
                         if a.watch_estimates else "") +
                      f"first ERROR (s from the first diagnosed stamp) "
                      f"{ {f: round((v - t0_ns) / 1e9, 4) for f, v in first_err.items()} }; "
                      f"CPU s (user+sys) estimator {cpu['est']:.2f}, detector {cpu['det']:.2f}, "
                      f"replay {cpu_rp:.2f}; load {os.getloadavg()[0]:.2f}",
                      flush=True)
    finally:
        for p in (est, det):
            p.stop()
        lis.close()
    for n, f in prof.items():      # written when the node exits (SIGINT: a clean exit)
        import pstats
        print(f"===== {n} (cProfile, {f}; tottime)")
        pstats.Stats(f).sort_stats("tottime").print_stats(25)
    return 0


if __name__ == "__main__":
    sys.exit(main())
