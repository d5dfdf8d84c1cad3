"""``fdi rotor``: the rotor-bearing system's offline tools (modes, study, bags).

``fdi rotor modes [--speed-rpm 1000] [--n 8] [--reduction guyan] [--json]`` prints the
damped natural frequencies [Hz], damping ratios and whirl directions of the lowest lateral
modes; ``fdi rotor study [--json FILE] [--reduction guyan] [--no-ukf]`` runs the EKF/UKF study
and prints its tables; ``fdi rotor make-bags [--out DIR] [--decimate 5]`` simulates the
measured rotor, the unbalance change and the bearing stiffness drop and writes them as
MCAP bags ``rotor_*`` (interface in ``docs/ROTOR.md``). Also ``python -m fdi_ros.tools.rotor``.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

BAGS = {
    "rotor_measured": "measured",
    "rotor_unbalance_change": "unbalance_change",
    "rotor_bearing_drop": "bearing_drop",
}


def _modes(argv) -> int:
    from ..models.rotor_modes import rotor_modes

    ap = argparse.ArgumentParser(prog="fdi rotor modes", description="damped lateral modes at a speed")
    ap.add_argument("--speed-rpm", type=float, default=1000.0)
    ap.add_argument("--n", type=int, default=8, help="number of modes (default 8)")
    ap.add_argument("--reduction", choices=["none", "guyan"], default="none")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if a.n < 1 or not a.speed_rpm >= 0:
        ap.error("--n must be >= 1 and --speed-rpm >= 0")
    modes = rotor_modes(rpm=a.speed_rpm, n_modes=a.n, reduction=None if a.reduction == "none" else a.reduction)
    if a.json:
        print(json.dumps({"speed_rpm": a.speed_rpm, "modes": [m.as_dict() for m in modes]}, indent=1))
        return 0
    print(f"rotor lateral modes at {a.speed_rpm:g} rpm ({a.speed_rpm / 60:.3f} Hz), model {a.reduction}")
    print(f"{'#':>3}{'f_d [Hz]':>12}{'zeta':>9}{'whirl':>10}{'kappa':>8}")
    for i, m in enumerate(modes, 1):
        print(f"{i:>3}{m.f_hz:>12.3f}{m.zeta:>9.4f}{m.whirl:>10}{m.kappa:>8.3f}")
    return 0


def _make_bags(argv) -> int:
    from ..bagio.rotor_bag import write_rotor_bag
    from ..models.rotor import MEASURED_SETS
    from ..sim.rotor_sim import simulate

    ap = argparse.ArgumentParser(prog="fdi rotor make-bags", description="write the rotor bags")
    ap.add_argument("--out", default="bags", help="output directory (default bags/)")
    ap.add_argument("--decimate", type=int, default=5, help="keep every n-th 1e-4 s sample (5: 2 kHz)")
    ap.add_argument("--force", action="store_true", help="replace existing bags")
    a = ap.parse_args(argv)
    if a.decimate < 1:
        ap.error("--decimate must be >= 1")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for name, sc in BAGS.items():
        p = out / name
        if p.exists():
            if not a.force:
                print(f"{p} exists (use --force to replace)", file=sys.stderr)
                return 1
            shutil.rmtree(p)
        write_rotor_bag(p, simulate(sc), MEASURED_SETS[4], a.decimate)
        size = sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
        print(f"wrote {p} ({size / 1e6:.2f} MB)")
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.split("\n\n")[1] if "\n\n" in __doc__ else __doc__)
        return 0
    cmd, rest = argv[0], argv[1:]
    if cmd == "modes":
        return _modes(rest)
    if cmd == "study":
        from ..evaluation.rotor_study import main as study_main
        return study_main(rest)
    if cmd == "make-bags":
        return _make_bags(rest)
    print(f"fdi rotor: unknown subcommand {cmd!r} (modes, study, make-bags)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
