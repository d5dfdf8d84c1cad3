"""``fdi rotor``: the rotor-bearing system's offline tools (modes, study, bags).

``fdi rotor modes [--speed-rpm 1000] [--n 8] [--reduction guyan] [--json]`` prints the
damped natural frequencies [Hz], damping ratios and whirl directions of the lowest lateral
modes; ``fdi rotor study [--json FILE] [--reduction guyan] [--no-ukf]`` runs the EKF/UKF study
and prints its tables; ``fdi rotor make-bags [--out DIR] [--decimate 5]`` simulates the
measured rotor, the unbalance change and the bearing stiffness drop and writes them as
MCAP bags ``rotor_*`` (interface in ``docs/ROTOR.md``); ``fdi rotor calibrate [--bags B …]
[--margin 1.0] [--noise 1e-7] [--seeds 1000 …] [--out rotor_detector.yaml]`` (default: the
working directory, never the shipped ``config/``) calibrates
the rotor detector (unbalance: vector rule on θ_c, θ_s; bearing: vector rule on the bearing
stiffness parameters kb_n2, kb_n10) on fault-free rotor bags, noise-free and with probe noise
added per seed, and checks it on the shipped bags (with noise, seed 0). Also ``python -m fdi_ros.tools.rotor``.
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


def _calibrate(argv) -> int:
    from ..bagio.actuator_bag import BagError
    from ..bagio.rotor_bag import read_rotor_bag
    from ..estimation.config import ConfigError
    from ..evaluation.rotor_detect import (CALIBRATION_NOISE, CALIBRATION_SEEDS, ROTOR_TEMPLATE,
                                           calibrate_rotor, rotor_detector_yaml, run_rotor, summary,
                                           with_noise)
    from ..paramfile import ParamFileError, bag_path
    from .common import ArgParser, check_output_file, fail, load_estimator, write_text

    prog = "fdi rotor calibrate"
    ap = ArgParser(prog=prog, description="calibrate the rotor detector on fault-free bags")
    ap.add_argument("--estimator", default="rotor", help="estimator preset or YAML (default rotor)")
    ap.add_argument("--bags", nargs="+", default=["rotor_measured"], help="fault-free rotor bags")
    ap.add_argument("--margin", type=float, default=1.0, help="C = max x (1 + margin), default 1.0")
    ap.add_argument("--check", nargs="*", default=["rotor_measured", "rotor_unbalance_change",
                                                   "rotor_bearing_drop"],
                    help="bags to run the calibrated detector on (report only)")
    ap.add_argument("--noise", type=float, default=CALIBRATION_NOISE,
                    help="probe noise σ [m] added to the fault-free bags (default 1e-7; 0: none)")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(CALIBRATION_SEEDS),
                    help="noise seeds (default 1000-1004; the tests use seeds from 0)")
    ap.add_argument("--check-noise", type=float, default=None,
                    help="probe noise added to the --check bags (default: --noise), seed 0")
    ap.add_argument("--out", help="output YAML (default rotor_detector.yaml in the working "
                                  "directory; an existing one is not replaced without --out)")
    a = ap.parse_args(argv)
    if not (a.margin >= 0 and a.noise >= 0) or a.margin == float("inf") or a.noise == float("inf"):
        ap.error("--margin and --noise must be finite numbers >= 0")
    if a.out is None:
        a.out = "rotor_detector.yaml"
        if Path(a.out).exists():
            return fail(prog, f"{a.out} exists in the working directory; give --out to choose "
                              f"the file (it is then replaced)")
    err = check_output_file(a.out)
    if err:
        return fail(prog, f"--out: {err}")
    try:
        cfg = load_estimator(a.estimator)
        clean = [read_rotor_bag(_bag(b, bag_path)) for b in a.bags]
    except (ConfigError, ParamFileError, FileNotFoundError, BagError) as e:
        return fail(prog, str(e))
    data = list(clean)
    if a.noise > 0:
        data += [with_noise(d, a.noise, s) for d in clean for s in a.seeds]
    params, worst = calibrate_rotor(cfg, ROTOR_TEMPLATE, data, margin=a.margin)
    text = rotor_detector_yaml(params, {
        "estimator": cfg.preset, "fault-free bags": a.bags,
        "noise": (f"noise-free and {a.noise:g} m, seeds {a.seeds}" if a.noise > 0 else "none"),
        "margin": a.margin,
        "max alarmable statistic": {f: float(f"{v:.4g}") for f, (v, _) in worst.items()},
        "where": {f: w for f, (_, w) in worst.items()},
        "floors": "vector rule C >= 5 (the seed's C); nis rule none"})
    err = write_text(a.out, text)
    if err:
        return fail(prog, err)
    for f in params["faults"]:
        print(f"{f}: rule {params[f]['rule']}, C = {params[f]['C']:.4g} "
              f"(max fault-free statistic {worst[f][0]:.4g})")
    print(f"wrote {a.out}")
    for b in a.check:
        try:
            d = read_rotor_bag(_bag(b, bag_path))
        except (FileNotFoundError, BagError) as e:
            print(f"  {b}: skipped ({e})")
            continue
        cn = a.noise if a.check_noise is None else a.check_noise
        d = with_noise(d, cn, 0)
        parts = []
        for f, v in summary(run_rotor(d, cfg, params)).items():
            first = "none" if v["first_alarm"] is None else f"{v['first_alarm']:.4f} s"
            parts.append(f"{f} first alarm {first} (alarm samples before/after 0.5 s: "
                         f"{v['alarm_samples_before']}/{v['alarm_samples_after']})")
        print(f"  {b}: " + "; ".join(parts))
    return 0


def _bag(name, bag_path):
    p = Path(name)
    return p if p.exists() else bag_path(name)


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
    if cmd == "calibrate":
        return _calibrate(rest)
    print(f"fdi rotor: unknown subcommand {cmd!r} (modes, study, make-bags, calibrate)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
