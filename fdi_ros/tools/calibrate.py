"""``fdi calibrate``: calibrate detector thresholds on fault-free runs and write the YAML.

Simulates the fault-free twins of the chosen data sets on calibration seeds (from 1000 up,
apart from the evaluation seeds), optionally also fault-free random variants (other loads
and references), runs the estimator with alarms disabled and writes
``detector_<preset>.yaml`` in the working directory (or ``--out``; never the shipped
``config/`` unless named there) with C = max statistic × (1 + margin). Fault-free bags can
be given instead with ``--bags``; a bag whose ground truth shows a fault is refused. Bags
recorded off a robot are read through the fleet node's mapping (``--params-file`` and/or
``--joint-states-topic``, ``--motor-joint``, … as for ``fdi identify``).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..bagio.actuator_bag import BagError, read_actuator_bag
from ..detection.calibrate import (calibrate_parallel, detector_yaml, mark_ambiguity,
                                   rules_from_template, sufficiency, template_rules)
from ..detection.detector import DetectorConfigError
from ..estimation.config import ConfigError
from ..paramfile import ParamFileError, bag_path, config_path, load_params
from ..sim.actuator_sim import simulate
from ..sim.scenario import data_set, random_variant
from ..identification.topics import (TopicMapError, add_topic_args, read_mapped_bag,
                                    topics_from_args)
from ..models import build_model
from .common import (ArgParser, check_output_file, check_rules, data_sets, fail, load_estimator,
                     nonneg_float, nonneg_int, warn, write_text)


def calibration_runs(sets, n_seeds: int, n_variants: int, first_seed=1000):
    """Fault-free runs per set: ``n_seeds`` noise seeds of the twin and ``n_variants`` random
    variants, for each seed family in ``first_seed`` (an int or a sequence of ints ≥ 1000:
    several families widen the class of loads and references the thresholds are fitted to)."""
    families = [first_seed] if isinstance(first_seed, int) else list(first_seed)
    scs = []
    for fam in families:
        for n in sets:
            for seed in range(fam, fam + n_seeds):
                scs.append(data_set(n, seed=seed).fault_free())
            for i in range(n_variants):
                rng = np.random.default_rng([n, fam + i, 7])
                scs.append(random_variant(data_set(n), rng, name=f"set{n}_cal{fam + i}").fault_free())
    groups: dict = {}
    for s in scs:
        groups.setdefault(s.model, []).append(s)
    out = []
    for g in groups.values():
        out.extend(simulate(g))
    return out


def main(argv=None) -> int:
    ap = ArgParser(prog="fdi calibrate", description=__doc__.splitlines()[0])
    ap.add_argument("--estimator", default="ekf_nl", help="preset name or YAML (default ekf_nl)")
    ap.add_argument("--template", default="detector_rules",
                    help="detector YAML defining the rules to calibrate (default config/detector_rules.yaml)")
    ap.add_argument("--rule", choices=["threshold", "rebase", "cusum"],
                    help="calibrate one rule for both faults instead of the template")
    ap.add_argument("--sets", type=data_sets, default="1,2,3,4", help="data sets 1-4, e.g. 3,4")
    ap.add_argument("--seeds", type=nonneg_int, default=10, help="calibration noise seeds per set")
    ap.add_argument("--variants", type=nonneg_int, default=40,
                    help="fault-free random variants per set and seed family (default 40)")
    ap.add_argument("--first-seed", default="1000,2000",
                    help="first calibration seed, or several comma-separated seed families "
                         "(each >= 1000; evaluation uses 0 up; default 1000,2000)")
    ap.add_argument("--margin", type=nonneg_float, default=0.1, help="C = max × (1 + margin), margin >= 0")
    ap.add_argument("--nis-gate", type=nonneg_float, default=None,
                    help="--rule rebase: NIS gate (default 40)")
    ap.add_argument("--tau", type=nonneg_float, default=None,
                    help="--rule rebase: baseline time constant [s] (default 0)")
    ap.add_argument("--bags", nargs="*", help="calibrate on these fault-free bags instead")
    ap.add_argument("--out", help="output YAML (default detector_<preset>.yaml in the working "
                                  "directory; an existing one is not replaced without --out)")
    add_scale_args(ap)
    add_topic_args(ap)
    a = ap.parse_args(argv)
    prog = "fdi calibrate"
    try:
        topics = topics_from_args(a)
    except TopicMapError as e:
        return fail(prog, str(e))
    if topics is not None and not a.bags:
        return fail(prog, "--params-file / the topic options map the topics of --bags; give --bags")
    try:
        cfg = load_estimator(a.estimator)
    except (ConfigError, ParamFileError, FileNotFoundError) as e:
        return fail(prog, str(e))
    if a.rule != "rebase":
        for opt, v in (("--nis-gate", a.nis_gate), ("--tau", a.tau)):
            if v is not None:
                warn(prog, f"{opt} is ignored: it applies only with --rule rebase")
    if a.rule:
        settings = ({"nis_gate": 40.0 if a.nis_gate is None else a.nis_gate,
                     "tau": 0.0 if a.tau is None else a.tau} if a.rule == "rebase" else {})
        try:
            rules = template_rules(a.rule, settings)
        except DetectorConfigError as e:
            return fail(prog, str(e))
        node = {}
    else:
        try:
            tpl = load_params(config_path(a.template), "detector")
            rules = rules_from_template(tpl)
        except (ParamFileError, FileNotFoundError, DetectorConfigError) as e:
            return fail(prog, str(e))
        node = {k: tpl[k] for k in ("hardware_id", "stale_timeout") if k in tpl}
    err = check_rules(cfg, rules)
    if err:
        return fail(prog, err)
    model = build_model(cfg.model, cfg.plant)
    for f in mark_ambiguity(rules, model):
        print(f"{f}: the embedded model ({cfg.model}) cannot tell a load from this fault; its "
              f"alarms will read 'ambiguous' with both candidates (ambiguous_load "
              f"{model.rigid_load_factor:g} N·m per A)")
    if a.out:
        out = a.out
    else:   # never the shipped config/ by default: the working directory, not overwritten
        out = f"detector_{cfg.preset}.yaml"
        if Path(out).exists():
            return fail(prog, f"{out} exists in the working directory; give --out to choose "
                              f"the file (it is then replaced)")
    err = check_output_file(out)
    if err:
        return fail(prog, f"--out: {err}")
    if a.bags:
        data = []
        for b in a.bags:
            try:
                d = (read_actuator_bag(bag_path(b)) if topics is None
                     else read_mapped_bag(bag_path(b), topics))
            except (BagError, FileNotFoundError) as e:
                return fail(prog, f"{b}: {e}")
            faults = {f: w for f, w in d.fault_windows().items() if w is not None}
            if faults:
                return fail(prog, f"{b}: its ground truth shows faults "
                                  f"({', '.join(f'{f} {w[0]:.2f}-{w[1]:.2f} s' for f, w in faults.items())}); "
                                  f"calibrate on fault-free bags only (e.g. the *_nofault twins)")
            if topics is not None and d.problem:
                warn(prog, f"{b}: {d.unusable} measurement(s) not usable (first: {d.problem}); "
                           f"{topics.describe()}")
            if not (d.truth or d.scenario):
                warn(prog, f"{b}: no ground truth in the bag; assumed fault-free")
            data.append(d)
        src = f"bags {a.bags}"
    else:
        sets = a.sets
        try:
            fams = [int(v) for v in str(a.first_seed).split(",") if v.strip()]
        except ValueError:
            return fail(prog, f"--first-seed: expected integers like 1000 or 1000,2000, got {a.first_seed!r}")
        if not fams or min(fams) < 1000:
            return fail(prog, f"--first-seed: must be >= 1000 (seeds below are evaluation seeds), got {a.first_seed}")
        if a.seeds + a.variants == 0:
            return fail(prog, "--seeds and --variants are both 0: no calibration runs")
        from ..sim.shift import EVALUATION_SEED0
        last = max(fams) + max(a.seeds, a.variants) - 1
        if last >= EVALUATION_SEED0:
            return fail(prog, f"--first-seed: calibration seeds must stay below {EVALUATION_SEED0} (the "
                              f"continuous-operation evaluation seeds), but {a.first_seed} with --seeds "
                              f"{a.seeds} / --variants {a.variants} reaches {last}")
        data = calibration_runs(sets, a.seeds, a.variants, fams)
        src = ", ".join(f"seeds {f}..{f + a.seeds - 1}" for f in fams)
        src = f"fault-free sets {sets}, {src}, {a.variants} variants per set and family"
    from tqdm import tqdm
    bar = tqdm(total=len(data), desc="calibrating", file=sys.stderr, disable=None)
    try:
        cal, info = calibrate_parallel(cfg, rules, data, margin=a.margin, scheduler=a.scheduler,
                                       jobs=a.jobs, progress=bar.update)
    except RuntimeError as e:
        bar.close()
        return fail(prog, str(e))
    bar.close()
    rc = report_sufficiency(info, a.fa_rate, 1.0 - a.confidence)
    for note in info.get("notes", []):
        print(f"note: {note}")
    text = detector_yaml(cal, **node, provenance={
        "estimator": cfg.preset, "rules": a.rule or a.template, "runs": f"{len(data)} ({src})",
        "margin": a.margin, "max statistic": {k: round(v, 4) for k, v in info["max_statistic"].items()},
        "worst run": info["worst_run"]})
    err = write_text(out, text)
    if err:
        return fail(prog, err)
    for r in cal:
        level = f"h = {r.h:.4g}" if r.rule == "cusum" else f"C = {r.C:.4g}"
        worst = info["worst_run"][r.fault]
        where = f"in {worst}" if worst else "in every run"
        print(f"{r.fault}: rule {r.rule}, {level} (max fault-free statistic "
              f"{info['max_statistic'][r.fault]:.4g} {where})")
    print(f"wrote {out}")
    return rc


def add_scale_args(ap) -> None:
    """Options for where the runs go and how much data the stated false-alarm rate needs."""
    ap.add_argument("--scheduler", help="dask.distributed scheduler address (tcp://host:8786): "
                                        "run the calibration runs on that cluster")
    ap.add_argument("--jobs", type=int, default=0, help="local processes (default: all cores)")
    ap.add_argument("--fa-rate", type=float, default=1e-4,
                    help="per-sample false-alarm rate to support (default 1e-4)")
    ap.add_argument("--confidence", type=float, default=0.95,
                    help="confidence of that claim (default 0.95)")


def report_sufficiency(info: dict, p: float, delta: float) -> int:
    """Print how much data the stated rate needs against what was seen, with a warning when
    there is too little (exit code 0: the YAML is still written)."""
    try:
        lines = sufficiency(info, p, delta)
    except ValueError as e:
        print(f"fdi calibrate: warning: {e}", file=sys.stderr)
        return 0
    # part of the calibration's report (stdout, after the thresholds' provenance), so that
    # stderr keeps only the problems with the command line
    for fault, ok, text in lines:
        print(("" if ok else "fdi calibrate: warning: too little data: ") + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
