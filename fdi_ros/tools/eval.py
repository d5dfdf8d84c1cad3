"""``fdi eval``: run estimator and detector offline on bags and score the alarms.

Per bag and fault it prints the first detection, the delay after onset, the alarm
intervals, the false-alarm samples (outside the fault's window, from the bag's ground
truth) and the wrong-isolation samples; ``--json`` writes them per bag
(``{"faults": {"actuator_current": {"alarms": [[t_on, t_off], …]}, …}}``), ``--plots`` draws
the seed's figures. ``--monte-carlo N`` simulates N noise seeds (``--variants``: also other
faults, loads and references) of one data set and reports detection rate, delay
distribution and false-alarm rate, on all cores. A bag that cannot be read is reported and
the others are still evaluated (exit code 1 then).
"""
from __future__ import annotations

import json
import os
import sys

import numpy as np

from ..bagio.actuator_bag import BagError, read_actuator_bag
from ..detection.detector import DetectorConfigError
from ..estimation.config import ConfigError
from ..evaluation import episodes as ep
from ..evaluation.runner import FAULT_KEYS, format_score, run, score
from ..paramfile import ParamFileError, bag_path
from .common import (ArgParser, check_output_file, check_rules, data_set, fail, load_estimator,
                     load_rules, make_output_dir, nonneg_float, nonneg_int, warn, write_text)

PROG = "fdi eval"


def _json_run(rr, sc, windows):
    out = {"faults": {}, "windows": windows, "samples": int(len(rr.t)),
           "rejected_samples": int(rr.rejected.sum())}
    for f in FAULT_KEYS:
        if f in sc:
            out["faults"][f] = sc[f]
    return out


def _with_backend(cfg, backend):
    """The estimator config with ``--backend`` applied (None: the preset's)."""
    if not backend:
        return cfg
    import dataclasses
    return dataclasses.replace(cfg, backend=backend)


def _mc_worker(args):
    scen_dicts, est, det, grace, backend = args
    from ..sim.actuator_sim import simulate
    from ..sim.scenario import Scenario
    cfg = _with_backend(load_estimator(est), backend)
    rules = load_rules(det)
    scs = [Scenario.from_dict(d) for d in scen_dicts]
    res = []
    for sim in simulate(scs):
        rr = run(sim, cfg, rules)
        sc = score(rr, sim.scenario.fault_windows(), grace)
        sc["name"] = sim.scenario.name
        res.append(sc)
    return res


def monte_carlo(a, est, det) -> int:
    from multiprocessing import get_context

    from tqdm import tqdm

    from ..sim.scenario import data_set, random_variant
    scs = []
    for seed in range(a.first_seed, a.first_seed + a.monte_carlo):
        s = data_set(a.set, seed=seed)
        if a.variants:
            s = random_variant(s, np.random.default_rng([a.set, seed, 11]), name=f"set{a.set}_var{seed}")
        scs.append(s)
        scs.append(s.fault_free())
    chunk = max(1, min(25, len(scs) // (2 * (os.cpu_count() or 1)) or 1))
    jobs = [([s.to_dict() for s in scs[i:i + chunk]], est, det, a.grace, a.backend)
            for i in range(0, len(scs), chunk)]
    results = []
    import time
    t0 = time.perf_counter()
    jobs_n = a.jobs or os.cpu_count()
    from ..slowstart import compile_notice

    if a.scheduler:                      # on a Dask cluster (tools.common.parallel_map)
        from .common import parallel_map
        with tqdm(total=len(scs), desc="monte-carlo", file=sys.stderr, disable=None) as bar:
            for r in parallel_map(_mc_worker, jobs, scheduler=a.scheduler):
                results.extend(r)
                bar.update(len(r))
    else:
        with get_context("spawn").Pool(jobs_n) as pool, compile_notice(PROG) as started:
            with tqdm(total=len(scs), desc="monte-carlo", file=sys.stderr, disable=None) as bar:
                for r in pool.imap(_mc_worker, jobs):
                    started()
                    results.extend(r)
                    bar.update(len(r))
    wall = time.perf_counter() - t0
    summary = {"set": a.set, "runs": a.monte_carlo, "variants": bool(a.variants),
               "seeds": [a.first_seed, a.first_seed + a.monte_carlo - 1], "faults": {},
               "wall_s": round(wall, 2), "processes": jobs_n if not a.scheduler else a.scheduler}
    for f in FAULT_KEYS:
        present = [r[f] for r in results if r[f]["present"]]
        delays = np.array([r["delay"] for r in present if r["detected"]], float)
        fa = sum(r[f]["false_alarm_samples"] for r in results)
        ff = sum(r[f]["fault_free_samples"] for r in results)
        wi = sum(r[f]["wrong_isolation_samples"] for r in results)
        runs_fa = sum(1 for r in results if r[f]["false_alarm_samples"] > 0)
        s = {"detection_rate": (len(delays) / len(present)) if present else None,
             "delay_median": float(np.median(delays)) if delays.size else None,
             "delay_p95": float(np.percentile(delays, 95)) if delays.size else None,
             "delay_max": float(delays.max()) if delays.size else None,
             "false_alarm_samples": int(fa), "fault_free_samples": int(ff),
             "false_alarm_rate": fa / ff if ff else None, "runs_with_false_alarms": runs_fa,
             "runs_total": len(results), "wrong_isolation_samples": int(wi)}
        summary["faults"][f] = s
        dr = "n/a" if s["detection_rate"] is None else f"{100 * s['detection_rate']:.1f} %"
        md = "n/a" if s["delay_median"] is None else f"{s['delay_median']:.3f} s"
        p95 = "n/a" if s["delay_p95"] is None else f"{s['delay_p95']:.3f} s"
        print(f"{f:<17} detection {dr}; delay median {md}, p95 {p95}; false-alarm samples "
              f"{fa}/{ff} ({100 * fa / max(ff, 1):.3f} %) in {runs_fa} of {len(results)} runs; "
              f"wrong isolation {wi}")
    print(f"wall time {wall:.1f} s for {len(scs)} runs (simulation + estimator + detector) "
          + (f"on {jobs_n} processes" if not a.scheduler else f"on the Dask cluster {a.scheduler}"))
    # every run's own score (name, per fault: detection, delay, alarm intervals, FA samples),
    # so a user can find the runs behind a rate
    summary["per_run"] = [{"name": r["name"], **{f: {k: r[f][k] for k in (
        "present", "first_detection", "delay", "alarms", "false_alarm_samples",
        "wrong_isolation_samples")} for f in FAULT_KEYS}} for r in results]
    if a.json:
        err = write_text(a.json, json.dumps(summary, indent=2))
        if err:
            return fail(PROG, err)
    return 0


def _moves(data) -> list:
    """Reference move times of a bag's scenario (labels false alarms), [] if unknown."""
    sc = getattr(data, "scenario", None)
    if isinstance(sc, dict):
        return [float(r[0]) for r in sc.get("reference", [])[1:]]
    if hasattr(sc, "reference"):
        return [float(r[0]) for r in sc.reference[1:]]
    return []


def evaluate_bag(b, cfg, rules, grace=0.05, clear_grace=0.2, settle=0.1, plots=None, mcap=None):
    """Read, run and score one bag: (text, JSON record, return code). Errors reading the bag
    give the message and return code 1 (the other bags are still evaluated). ``mcap``: also
    write the run there (:mod:`fdi_ros.tools.mcap_export`)."""
    from ..bagio.actuator_bag import fault_episodes
    try:
        path = bag_path(b)
        data = read_actuator_bag(path)
        eps = fault_episodes(data)
        windows = data.fault_windows()
    except (BagError, FileNotFoundError) as e:
        return f"{PROG}: {b}: {e}", {"error": str(e)}, 1
    from ..slowstart import compile_notice

    with compile_notice(PROG):   # a cold numba cache: say so within 2 s
        rr = run(data, cfg, rules)
    wrote = ""
    if mcap:
        from .mcap_export import write_run_mcap
        try:
            n = write_run_mcap(mcap, rr, data, rules)
        except OSError as e:
            return f"{PROG}: error: cannot write {mcap}: {e.strerror or e}", {"error": str(e)}, 2
        wrote = f"\n  wrote {mcap} ({n} messages: /fdi/estimate, /diagnostics)"
    if not (data.truth or data.scenario):
        # no ground truth: every alarm would count as a false alarm; report alarms only
        text, rec = _alarms_only(str(b), rr)
        return text + wrote, rec, 0
    if any(len(eps.get(f, [])) > 1 for f in FAULT_KEYS):
        sc = ep.legacy_score(rr.t, rr.active, eps, grace)
    else:
        sc = score(rr, windows, grace)
    es = ep.score_run(rr.t, rr.active, eps, moves=_moves(data), detect_grace=grace,
                      clear_grace=clear_grace, settle=settle)
    lines = [format_score(str(b), sc), ep.format_summary(ep.summarize([es]), indent="  episodes: ")]
    if wrote:
        lines.append(wrote.lstrip("\n"))
    if rr.rejected.any():
        lines.append(f"  ({int(rr.rejected.sum())} samples rejected: NaN, wrong size or time not increasing)")
    rec = _json_run(rr, sc, windows)
    rec["episodes"] = es
    if plots:
        from ..evaluation.plots import plot_run
        os.makedirs(plots, exist_ok=True)
        for f in plot_run(rr, data, windows, cfg, plots, os.path.basename(str(path).rstrip("/"))):
            lines.append(f"  plot {f}")
    return "\n".join(lines), rec, 0


def _bag_worker(args):
    b, est, det, backend, grace, clear_grace, settle, plots = args
    cfg = _with_backend(load_estimator(est), backend)
    return evaluate_bag(b, cfg, load_rules(det), grace, clear_grace, settle, plots)


def main(argv=None) -> int:
    ap = ArgParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("bags", nargs="*", help="bag directories (or shipped names like set3)")
    ap.add_argument("--estimator", default="ekf_nl", help="preset name or YAML (default ekf_nl)")
    ap.add_argument("--detector", help="detector YAML (default detector_<preset>)")
    ap.add_argument("--json", help="write results as JSON")
    ap.add_argument("--plots", help="directory for PNG figures")
    ap.add_argument("--mcap", metavar="OUT.mcap",
                    help="write the run's estimates and per-sample diagnostics as MCAP (one bag; "
                         "opens in Foxglove, see fdi_ros/tools/mcap_export.py)")
    ap.add_argument("--grace", type=nonneg_float, default=0.05,
                    help="seconds after a fault's end still counted as its window (legacy false-alarm "
                         "samples; episode detection window; >= 0)")
    ap.add_argument("--clear-grace", type=nonneg_float, default=0.2,
                    help="episode scoring: seconds after a fault's end in which its alarm may still be "
                         "on without counting as a false alarm (default 0.2, the clear-time target)")
    ap.add_argument("--settle", type=nonneg_float, default=0.1,
                    help="episode scoring: an alarm has cleared once it stays off this long (default 0.1 s)")
    ap.add_argument("--monte-carlo", type=nonneg_int, default=0, metavar="N",
                    help="simulate N noise seeds of --set (0: evaluate the bags given)")
    ap.add_argument("--set", type=data_set, default=4, help="data set 1-4 for --monte-carlo (default 4)")
    ap.add_argument("--variants", action="store_true", help="Monte-Carlo over random variants")
    ap.add_argument("--first-seed", type=nonneg_int, default=0)
    ap.add_argument("--jobs", type=nonneg_int, default=0, help="processes (default 0: one per core)")
    ap.add_argument("--scheduler", help="dask.distributed scheduler address (tcp://host:8786): run "
                                        "the Monte-Carlo runs and the bags on that cluster")
    ap.add_argument("--markdown", action="store_true", help="also print a Markdown results table")
    ap.add_argument("--backend", choices=("numpy", "numba", "auto"),
                    help="EKF backend (default: the preset's; numba = compiled fast path, "
                         "equal to numpy to 1e-9)")
    a = ap.parse_args(argv)
    try:
        cfg = _with_backend(load_estimator(a.estimator), a.backend)
        det = a.detector or f"detector_{cfg.preset}"
        rules = load_rules(det)
    except (ConfigError, ParamFileError, DetectorConfigError, FileNotFoundError) as e:
        return fail(PROG, str(e))
    err = check_rules(cfg, rules)
    if err:
        return fail(PROG, err)
    # output paths are checked before the (possibly long) run, so its result is not lost
    err = ((a.json and check_output_file(a.json)) or (a.mcap and check_output_file(a.mcap))
           or (a.plots and make_output_dir(a.plots)))
    if err:
        return fail(PROG, err)
    if a.mcap and (a.monte_carlo or len(a.bags) != 1):
        return fail(PROG, f"--mcap writes the run of one bag; give exactly one bag "
                          f"(got {'--monte-carlo' if a.monte_carlo else len(a.bags)})")
    if a.monte_carlo:
        try:
            return monte_carlo(a, a.estimator, det)
        except RuntimeError as e:
            return fail(PROG, str(e))
    if not a.bags:
        return fail(PROG, "give at least one bag (or --monte-carlo N)")
    for nm in ("grace", "clear_grace", "settle"):
        v = getattr(a, nm)
        if not (np.isfinite(v) and v >= 0):
            return fail(PROG, f"--{nm.replace('_', '-')} must be a non-negative number of seconds, got {v}")
    results, rc = {}, 0
    n_proc = max(1, min(a.jobs or os.cpu_count() or 1, len(a.bags)))
    jobs = [(b, a.estimator, det, a.backend, a.grace, a.clear_grace, a.settle, a.plots) for b in a.bags]
    if a.scheduler:                      # on a Dask cluster, the same per-bag worker
        from .common import parallel_map
        try:
            outs = parallel_map(_bag_worker, jobs, scheduler=a.scheduler)
        except RuntimeError as e:
            return fail(PROG, str(e))
    elif n_proc > 1:
        from multiprocessing import get_context
        with get_context("spawn").Pool(n_proc) as pool:
            outs = list(pool.imap(_bag_worker, jobs))
    else:
        outs = (evaluate_bag(b, cfg, rules, a.grace, a.clear_grace, a.settle, a.plots, a.mcap)
                for b in a.bags)
    for b, (text, rec, code) in zip(a.bags, outs):
        print(text, file=sys.stderr if code else sys.stdout)
        results[b] = rec
        rc = max(rc, code)
        if rec.get("scored") is False:
            warn(PROG, f"{b}: no ground truth in the bag (/actuator/ground_truth, /actuator/scenario): "
                       f"alarms only, detection and false alarms cannot be scored")
    scored = [r["episodes"] for r in results.values() if "episodes" in r]
    total = ep.summarize(scored)
    if len(scored) > 1:
        print(f"total over {len(scored)} bags (episode scoring, clear grace {a.clear_grace} s):")
        print(ep.format_summary(total))
    if a.json:
        err = write_text(a.json, json.dumps(
            {"estimator": cfg.preset, "detector": str(det), "bags": results,
             "episode_summary": total,
             "episode_scoring": {"detect_grace": a.grace, "clear_grace": a.clear_grace,
                                 "settle": a.settle}}, indent=2))
        if err:
            return fail(PROG, err)
    if a.markdown:
        print(markdown_table(cfg.preset, results))
    return rc


def _alarms_only(name: str, rr):
    """A bag without ground truth (no ``/actuator/ground_truth`` or ``/actuator/scenario``):
    (text, JSON record) with its alarm intervals and no detection or false-alarm figures."""
    from ..evaluation.runner import intervals

    rec = {"scored": False, "samples": int(len(rr.t)), "rejected_samples": int(rr.rejected.sum()),
           "faults": {}}
    lines = [f"{name}: (no ground truth: alarms only, not scored)"]
    for f, act in rr.active.items():
        al = intervals(rr.t, act)
        rec["faults"][f] = {"alarms": al}
        lines.append(f"  {f:<17} alarms {', '.join(f'{x:.2f}–{y:.2f}' for x, y in al) or 'none'}")
    return "\n".join(lines), rec


def markdown_table(preset: str, results: dict) -> str:
    rows = [f"| {preset}, bag | current fault: detected (delay) | alarms | FA / wrong-iso samples "
            f"| sensor fault: detected (delay) | alarms | FA / wrong-iso samples |",
            "|---|---|---|---|---|---|---|"]
    for b, r in results.items():
        if "error" in r:
            rows.append(f"| {b} | error: {r['error']} | | | | | |")
            continue
        if not r.get("scored", True):
            rows.append(f"| {b} | no ground truth: not scored | | | | | |")
            continue
        cells = [str(b)]
        for f in FAULT_KEYS:
            s = r["faults"][f]
            if s["present"]:
                cells.append(f"{s['first_detection']:.2f} s ({s['delay']:.2f} s)" if s["detected"] else "missed")
            else:
                cells.append("absent")
            cells.append(", ".join(f"{x:.2f}–{y:.2f}" for x, y in s["alarms"]) or "none")
            cells.append(f"{s['false_alarm_samples']} / {s['wrong_isolation_samples']}")
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


if __name__ == "__main__":
    sys.exit(main())
