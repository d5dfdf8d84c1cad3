"""``fdi make-bags``: simulate the benchmark data sets and write them as MCAP bags.

Writes the four data sets of ACTUATOR.md and their fault-free twins (``set1`` …
``set4``, ``set1_nofault`` …) and, on request, Monte-Carlo variants: other noise seeds
(``--seeds``) and, with ``--variants``, other fault sizes and signs, onsets, load sizes and
reference sequences (:func:`fdi_ros.sim.scenario.random_variant`). With ``--shift`` it writes
continuous-operation runs instead (:mod:`fdi_ros.sim.shift`, docs/CONTINUOUS.md): ``--duration``
seconds of random reference moves, loads and intermittent current and sensor faults, every
episode's ground truth in the bag, on evaluation seeds (20000 up) or, with
``--purpose calibration``, calibration seeds (10000–19999).
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

from ..bagio.actuator_bag import write_sim_bag
from ..sim.actuator_sim import simulate
from ..sim.scenario import data_set, random_variant
from .common import ArgParser, data_sets, fail, make_output_dir, nonneg_int, positive_int


def scenarios(sets, seeds, variants: bool, fault_free: bool, first_seed: int = 0):
    out = []
    for n in sets:
        for i, seed in enumerate(range(first_seed, first_seed + seeds)):
            base = data_set(n, seed=seed)
            if variants:
                rng = np.random.default_rng([n, seed])
                base = random_variant(base, rng, name=f"set{n}_var{seed}")
            elif seeds > 1 or first_seed:
                base = base.with_(name=f"set{n}_seed{seed}")
            out.append(base)
            if fault_free:
                out.append(base.fault_free())
    return out


def hard_cases(sets, seeds: int = 1, first_seed: int = 0):
    """The same-sign cases: a current fault of the load's sign (F_a < 0 beside the usual
    load) and a load that assists (Q_l < 0) beside the usual positive current fault."""
    out = []
    for n in sets:
        for seed in range(first_seed, first_seed + seeds):
            base = data_set(n, seed=seed)
            sfx = "" if seeds == 1 and not first_seed else f"_seed{seed}"
            out.append(base.with_(name=f"set{n}_negfa{sfx}", F_a=-base.F_a))
            out.append(base.with_(name=f"set{n}_negload{sfx}", Q_l=-base.Q_l))
    return out


def _shift_job(args):
    """Simulate one shift scenario and write its bag (a worker of :func:`write_shift`)."""
    scen, path, storage = args
    from ..sim.shift import ShiftScenario, simulate_shift
    sim = simulate_shift(ShiftScenario.from_dict(scen))
    write_sim_bag(path, sim, storage=storage)
    counts = {k: len(v) for k, v in sim.scenario.fault_episodes().items()}
    return str(path), len(sim.t), counts


def write_shift(a, sets, out: Path) -> int:
    """``--shift``: draw the scenarios, check the seeds and write the bags on ``--jobs`` cores."""
    from ..sim.shift import CALIBRATION_SEEDS, EVALUATION_SEED0, draw
    first = a.first_seed if a.first_seed is not None else (
        CALIBRATION_SEEDS[0] if a.purpose == "calibration" else EVALUATION_SEED0)
    try:
        amps = [None] if not a.amplitude else [float(v) for v in a.amplitude.split(",")]
    except ValueError:
        print(f"fdi make-bags: --amplitude must be comma-separated numbers in rad, got {a.amplitude!r}",
              file=sys.stderr)
        return 2
    jobs = []
    try:
        for n in sets:
            for amp in amps:
                for seed in range(first, first + a.seeds):
                    sc = draw(n, seed, a.duration, amplitude=amp, family=a.family,
                              assist_fraction=a.assist_fraction, purpose=a.purpose)
                    path = out / sc.name
                    if path.exists():
                        if not a.force:
                            print(f"fdi make-bags: {path} exists (use --force to replace)", file=sys.stderr)
                            return 1
                        shutil.rmtree(path)
                    jobs.append((sc.to_dict(), path, a.storage))
    except ValueError as e:
        print(f"fdi make-bags: {e}", file=sys.stderr)
        return 2
    import os
    n_proc = max(1, min(a.jobs or os.cpu_count() or 1, len(jobs)))
    if n_proc > 1:
        from multiprocessing import get_context
        with get_context("spawn").Pool(n_proc) as pool:
            results = list(pool.imap(_shift_job, jobs))
    else:
        results = [_shift_job(j) for j in jobs]
    for path, k, counts in results:
        eps = ", ".join(f"{v} {c}" for c, v in counts.items())
        print(f"wrote {path}  ({k} samples; episodes: {eps})")
    print(f"{len(results)} shift bags in {out} ({a.purpose} seeds {first}..{first + a.seeds - 1})")
    return 0


def main(argv=None) -> int:
    ap = ArgParser(prog="fdi make-bags", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bags", help="output directory (default: bags)")
    ap.add_argument("--sets", type=data_sets, default="1,2,3,4", help="data sets 1-4, e.g. 3,4")
    ap.add_argument("--seeds", type=positive_int, default=1, help="noise seeds per set (>= 1, default 1)")
    ap.add_argument("--first-seed", type=nonneg_int, default=None,
                    help="first seed (default 0; --shift: 20000, or 10000 with --purpose calibration)")
    ap.add_argument("--variants", action="store_true", help="randomise faults, load, reference")
    ap.add_argument("--no-fault-free", action="store_true", help="skip the fault-free twins")
    ap.add_argument("--hard-cases", action="store_true",
                    help="write the same-sign cases instead: negative current fault beside the usual "
                         "load (set<n>_negfa) and an assisting load (set<n>_negload)")
    ap.add_argument("--shift", action="store_true",
                    help="write continuous-operation runs (random reference moves, loads, intermittent "
                         "current and sensor faults; docs/CONTINUOUS.md) instead of the data sets")
    ap.add_argument("--duration", type=float, default=300.0, help="--shift: run length in s (default 300)")
    ap.add_argument("--amplitude", help="--shift: reference amplitude(s) A in rad, comma-separated "
                                        "(default the set's: 0.05 for sets 1-3, 0.15 for set 4)")
    ap.add_argument("--family", choices=["main", "same_sign"], default="main",
                    help="--shift: main (opposing loads, positive current faults) or same_sign "
                         "(assisting loads, negative current faults beside a load)")
    ap.add_argument("--assist-fraction", type=float,
                    help="--shift: fraction of loads that assist (Q_l < 0); default 0 (main), 0.5 (same_sign)")
    ap.add_argument("--purpose", choices=["evaluation", "calibration"], default="evaluation",
                    help="--shift: seed range, evaluation 20000 up (default) or calibration 10000-19999")
    ap.add_argument("--jobs", type=nonneg_int, default=0, help="--shift: processes (default all cores)")
    ap.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    ap.add_argument("--force", action="store_true", help="replace existing bags")
    a = ap.parse_args(argv)
    sets = a.sets
    out = Path(a.out)
    err = make_output_dir(out)
    if err:
        return fail("fdi make-bags", f"--out: {err}")
    if a.shift:
        if a.variants or a.hard_cases:
            print("fdi make-bags: --shift cannot be combined with --variants or --hard-cases "
                  "(use --family same_sign for the same-sign cases)", file=sys.stderr)
            return 2
        return write_shift(a, sets, out)
    if a.first_seed is None:
        a.first_seed = 0
    if a.hard_cases:
        scs = hard_cases(sets, a.seeds, a.first_seed)
    else:
        scs = scenarios(sets, a.seeds, a.variants, not a.no_fault_free, a.first_seed)
    # simulate in batches sharing model kind (vectorised over seeds)
    by_kind: dict = {}
    for s in scs:
        by_kind.setdefault((s.model, s.duration), []).append(s)
    n = 0
    for group in by_kind.values():
        for sim in simulate(group):
            path = out / sim.scenario.name
            if path.exists():
                if not a.force:
                    print(f"fdi make-bags: {path} exists (use --force to replace)", file=sys.stderr)
                    return 1
                shutil.rmtree(path)
            try:
                write_sim_bag(path, sim, storage=a.storage)
            except OSError as e:
                return fail("fdi make-bags", f"cannot write {path}: {e.strerror or e}")
            n += 1
            print(f"wrote {path}  ({len(sim.t)} samples, model {sim.scenario.model})")
    print(f"{n} bags in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
