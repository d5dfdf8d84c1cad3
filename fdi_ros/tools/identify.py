"""``fdi identify``: identify your actuator's soft model and noise levels from fault-free bags.

Reads fault-free recordings in the bag interface (``/actuator/joint_states``,
``/actuator/speed_command``), fits the soft model's physical parameters (inertias, gear
stiffness and damping, frictions, velocity-loop constants) and the noise levels
σ_n, σ_s, σ_d by prediction-error identification (:mod:`fdi_ros.identification.fit`),
prints each with its 95 % interval or the reason it is held at its prior, tests the fit
(innovation whiteness, NIS against its χ² band) and writes an estimator YAML to use with
``fdi calibrate --estimator`` and ``fdi eval`` / the nodes. ``--plots DIR`` draws measured
versus simulated outputs and the innovations' autocorrelation.

Bags recorded off a robot are read through the fleet node's mapping: ``--params-file``
(the fleet node's parameter file, ``--actuator`` naming the actuator) and/or the same
parameters as options (``--joint-states-topic``, ``--motor-joint``, ``--servo-joint``,
``--command-topic`` + ``--command-joint``, or ``--command-array-topic`` +
``--command-index``); :mod:`fdi_ros.identification.topics`.
"""
from __future__ import annotations

import os
import sys
import time

from ..estimation.config import ConfigError, EKFConfig
from ..identification.data import IdentificationError, load_recordings
from ..identification.fit import Options, Problem, identify
from ..identification.parameters import FREE
from ..identification.topics import TopicMapError, add_topic_args, topics_from_args
from ..identification.report import estimator_yaml, format_report, plot_fit, quality
from ..models.actuator import ActuatorParams
from ..paramfile import ParamFileError, config_path, load_params
from .common import ArgParser, fail

PROG = "fdi identify"


def main(argv=None) -> int:
    ap = ArgParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("bags", nargs="+", help="fault-free bag directories (MCAP or sqlite3)")
    ap.add_argument("--model", default="soft", help="model to identify (only 'soft')")
    ap.add_argument("--base", default="ekf_nl",
                    help="estimator preset or YAML giving the prior plant and the tuning the "
                         "output keeps (default ekf_nl)")
    ap.add_argument("--out", default="my_actuator.yaml", help="estimator YAML to write")
    ap.add_argument("--plots", help="directory for the measured-vs-simulated figure")
    ap.add_argument("--free", default=",".join(FREE),
                    help=f"parameters to estimate (default {','.join(FREE)})")
    ap.add_argument("--max-rel-ci", type=float, default=0.5,
                    help="95 %% half width (fraction) above which a parameter counts as not "
                         "identifiable and is held at its prior (default 0.5)")
    ap.add_argument("--threads", type=int, default=0, help="threads for the Jacobian (0: all cores)")
    add_topic_args(ap)
    a = ap.parse_args(argv)
    try:
        topics = topics_from_args(a)
    except TopicMapError as e:
        return fail(PROG, str(e))
    if topics is not None:
        print(f"reading {topics.describe()}")
    if a.model != "soft":
        return fail(PROG, f"--model: only 'soft' can be identified (the EKF-NL's model), got {a.model!r}")
    if not 0 < a.max_rel_ci < 10:
        return fail(PROG, f"--max-rel-ci: must be in (0, 10), got {a.max_rel_ci}")
    try:
        base = load_params(config_path(a.base), "estimator")
        cfg = EKFConfig.from_dict(base)
    except (ConfigError, ParamFileError, FileNotFoundError) as e:
        return fail(PROG, f"--base: {e}")
    if cfg.model != "soft":
        return fail(PROG, f"--base: the base estimator's model must be 'soft', got {cfg.model!r}")
    prior = ActuatorParams.from_dict(cfg.plant)
    free = tuple(s.strip() for s in a.free.split(",") if s.strip())
    sn = float(cfg.R[0, 0]) ** 0.5
    ss = float(cfg.R[1, 1]) ** 0.5 * prior.alpha
    opts = Options(free=free,
                   max_rel_ci=a.max_rel_ci, threads=a.threads,
                   noise0=(sn, ss, cfg.input_noise_std or 1.0))
    t0 = time.perf_counter()
    try:
        segs = load_recordings(a.bags, prior.alpha, topics, log=print)
        if abs(segs[0].T - cfg.sample_time) > 1e-9:
            print(f"note: the recordings' sample time {segs[0].T:g} s differs from the base "
                  f"preset's {cfg.sample_time:g} s; the output uses the recordings'")
        res = identify(segs, prior, opts, log=lambda m: print(m, file=sys.stderr))
        prob = Problem(segs, prior.with_(T=segs[0].T), opts)
    except (IdentificationError, ValueError) as e:
        return fail(PROG, str(e))
    q = quality(prob, res)
    print(f"{sum(len(s.u) for s in segs)} samples ({sum(s.duration for s in segs):.1f} s) "
          f"from {len(segs)} recording(s), T = {segs[0].T:g} s")
    print(format_report(res, q))
    preset = os.path.splitext(os.path.basename(a.out))[0]
    base = dict(base)
    base["sample_time"] = round(float(segs[0].T), 9)   # the median of float stamps: 0.0099999…
    text = estimator_yaml(base, res, preset, prior.alpha, a.bags)
    try:
        EKFConfig.from_dict(load_params_text(text))
    except ConfigError as e:  # pragma: no cover - would be a defect of the writer
        return fail(PROG, f"the written estimator does not validate: {e}")
    with open(a.out, "w") as f:
        f.write(text)
    print(f"wrote {a.out} (use: fdi calibrate --estimator {a.out} --bags HELD_OUT_BAGS...)")
    if a.plots:
        for f in plot_fit(prob, res, q, a.plots):
            print(f"plot {f}")
    print(f"identification time {time.perf_counter() - t0:.1f} s")
    return 0


def load_params_text(text: str) -> dict:
    import yaml
    d = yaml.safe_load(text)
    return next(iter(d.values()))["ros__parameters"]


if __name__ == "__main__":
    sys.exit(main())
