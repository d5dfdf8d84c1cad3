"""Probe: a load held for minutes, or a current fault that persists, on a continuous run.

The shift harness's loads last 0.5–3 s and its faults 0.3–2 s. This probe takes one shift
scenario (calibration seed ``--seed``, data set ``--set``, no faults of its own), keeps its
reference moves and its loads outside the hold, and puts in one load of ``--load`` N·m or
one current fault of ``--fault`` × the set's F_a, from 20 s on for ``--hold`` seconds. It
prints, for a load, the current alarm samples during the hold, in the 5 s after the
removal and in all; for a fault, the share of the hold that is alarmed and when the alarm
first dropped. Results: docs/CONTINUOUS_DESIGN.md, "Loads held for minutes, faults that
persist".

    python bench/long_hold_probe.py --set 3 --load 40 --hold 900
    python bench/long_hold_probe.py --set 4 --fault 1.2 --hold 1800
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

import fdi_ros  # noqa: F401  (one BLAS thread, before numpy)
import numpy as np

from fdi_ros.evaluation.runner import run
from fdi_ros.sim import shift
from fdi_ros.sim.shift import Episode
from fdi_ros.tools.common import load_estimator, load_rules

ONSET = 20.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    what = ap.add_mutually_exclusive_group(required=True)
    what.add_argument("--load", type=float, help="load torque held [N·m]")
    what.add_argument("--fault", type=float, help="current fault held, × the set's F_a")
    ap.add_argument("--hold", type=float, default=120.0, help="seconds held (default 120)")
    ap.add_argument("--set", type=int, default=3)
    ap.add_argument("--seed", type=int, default=10050)
    ap.add_argument("--estimator", default="ekf_nl_shift")
    ap.add_argument("--detector", default="detector_ekf_nl_shift")
    a = ap.parse_args(argv)
    H = a.hold
    sc = shift.draw(a.set, a.seed, ONSET + H + 60.0, purpose="calibration", n_current=(0, 0),
                    n_sensor=(0, 0))
    if a.load is not None:
        held = Episode("load", ONSET, ONSET + H, a.load, 0.0, ())
    else:
        held = Episode("actuator_current", ONSET, ONSET + H, a.fault * sc.F_a, 0.0, ())
    eps = [e for e in sc.episodes if e.end < ONSET - 1 or e.onset > ONSET + H + 1] + [held]
    sc = dataclasses.replace(sc, episodes=tuple(sorted(eps, key=lambda e: e.onset)))
    rr = run(shift.simulate_shift(sc), load_estimator(a.estimator), load_rules(a.detector))
    act, t = rr.active["actuator_current"], rr.t
    moves = sum(1 for m in sc.moves() if ONSET < m < ONSET + H)
    during = (t > ONSET) & (t < ONSET + H)
    if a.load is not None:
        after = (t >= ONSET + H) & (t < ONSET + H + 5.0)
        print(f"set {a.set}: load {a.load:g} N·m held {H:g} s ({moves} reference moves): current "
              f"alarm samples during the hold {int(act[during].sum())}, in the 5 s after its "
              f"removal {int(act[after].sum())}, in all {int(act.sum())}")
    else:
        hold = (t >= ONSET + 0.1) & (t < ONSET + H)
        off = t[hold][~act[hold]]
        print(f"set {a.set}: current fault {a.fault * sc.F_a:.2f} A held {H:g} s ({moves} reference "
              f"moves): alarmed {100 * act[hold].mean():.1f} % of the hold; first off "
              + (f"{off[0] - ONSET:.2f} s after the onset" if len(off) else "never"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
