"""``fdi make-bags``: simulate the benchmark data sets and write them as MCAP bags.

Writes the four data sets of ACTUATOR.md and their fault-free twins (``set1`` …
``set4``, ``set1_nofault`` …) and, on request, Monte-Carlo variants: other noise seeds
(``--seeds``) and, with ``--variants``, other fault sizes and signs, onsets, load sizes and
reference sequences (:func:`fdi_ros.sim.scenario.random_variant`).
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np

from ..bagio.actuator_bag import write_sim_bag
from ..sim.actuator_sim import simulate
from ..sim.scenario import data_set, random_variant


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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="fdi make-bags", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bags", help="output directory (default: bags)")
    ap.add_argument("--sets", default="1,2,3,4", help="data sets, e.g. 3,4")
    ap.add_argument("--seeds", type=int, default=1, help="noise seeds per set (default 1)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--variants", action="store_true", help="randomise faults, load, reference")
    ap.add_argument("--no-fault-free", action="store_true", help="skip the fault-free twins")
    ap.add_argument("--hard-cases", action="store_true",
                    help="write the same-sign cases instead: negative current fault beside the usual "
                         "load (set<n>_negfa) and an assisting load (set<n>_negload)")
    ap.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    ap.add_argument("--force", action="store_true", help="replace existing bags")
    a = ap.parse_args(argv)
    try:
        sets = [int(s) for s in a.sets.split(",")]
    except ValueError:
        print(f"fdi make-bags: --sets must be comma-separated integers, got {a.sets!r}", file=sys.stderr)
        return 2
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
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
            write_sim_bag(path, sim, storage=a.storage)
            n += 1
            print(f"wrote {path}  ({len(sim.t)} samples, model {sim.scenario.model})")
    print(f"{n} bags in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
