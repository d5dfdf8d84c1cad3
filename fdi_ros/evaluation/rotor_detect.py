"""Rotor fault detection offline: run estimator + detector over rotor bags, calibrate, score.

``run_rotor(data, ekf_cfg, detector_params)`` feeds a :class:`~fdi_ros.bagio.rotor_bag.RotorData`
(``read_rotor_bag``) through the same ``ParameterEKF`` and detector
(:func:`fdi_ros.detection.joint.detector_from_dict`) the nodes use, sample by sample, with the
filter time from the first measurement — what the estimator and detector nodes publish.
``calibrate_rotor`` is the rotor's ``fdi calibrate``: it runs fault-free data with the alarms
disabled (C = ∞), takes per fault the largest decision statistic after the rule's warm-up that
could raise an alarm (the running minimum over ``on_count`` samples; inhibited samples do
not count) and sets C = max × (1 + margin), but never below ``floor`` (the vector rule's
floor is the seed's C = 5: on noise-free data the fault-free maximum is ~0.01 σ, and a
threshold that small would alarm on any real noise). ``ROTOR_TEMPLATE`` is the shipped rule
set: ``unbalance`` (vector rule on θ_c, θ_s) and ``bearing`` (NIS rule, inhibited by the
unbalance rule).

The bearing rule is the same vector rule on the bearing-stiffness parameters
``[kb_n2, kb_n10]`` of the augmented filter (``config/rotor.yaml``), inhibited by the
unbalance rule. :func:`with_noise` adds probe noise to a bag's data (fixed seed); the shipped
thresholds are calibrated on the fault-free bag noise-free and with 100 nm noise, seeds
1000–1004 (:data:`CALIBRATION_SEEDS`); tests use seeds from 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ROTOR_TEMPLATE = {
    "hardware_id": "rotor",
    "stale_timeout": 1.0,
    "raw_cdr": True,      # detector node: estimates and statuses as CDR bytes (nodes.cdr)
    "take_all": True,     # detector node: every queued estimate per executor wake
    "faults": ["unbalance", "bearing"],
    "unbalance": {"rule": "vector", "param": ["theta_c", "theta_s"], "label": "unbalance",
                  "unit": "kg m", "on_count": 3, "off_count": 20, "warn_fraction": 0.8,
                  "warmup": 0.1},
    "bearing": {"rule": "vector", "param": ["kb_n2", "kb_n10"], "label": "bearing", "unit": "",
                "on_count": 3, "off_count": 20, "warn_fraction": 0.8, "warmup": 0.25,
                "inhibit": ["unbalance"]},
}
#: the noise level [m] and seeds of the shipped calibration (kept apart from the test seeds,
#: which start at 0): the fault-free bag, noise-free and with this probe noise added
CALIBRATION_NOISE = 1e-7
CALIBRATION_SEEDS = tuple(range(1000, 1005))


def with_noise(data, std: float, seed: int):
    """A copy of a :class:`~fdi_ros.bagio.rotor_bag.RotorData` with white Gaussian probe
    noise of σ = ``std`` [m] added to every displacement (``numpy`` generator ``seed``)."""
    from dataclasses import replace

    if not std > 0:
        return data
    y = data.y + std * np.random.default_rng(seed).standard_normal(data.y.shape)
    from pathlib import Path

    return replace(data, y=y, path=f"{Path(data.path).name} + {std:g} m noise, seed {seed}")
FLOORS = {"vector": 5.0, "nis": 0.0}


@dataclass
class RotorRun:
    t: np.ndarray
    stamps: np.ndarray          # measurement stamps [ns]
    stat: dict                  # fault -> (K,)
    level: dict
    active: dict
    gated: dict
    estimate: dict
    sigma: dict
    nis: np.ndarray
    theta: np.ndarray           # (K, nθ)


#: the estimator node publishes every k-th rotor estimate (``publish_every``, the rotor
#: adapter's default): the detector decides at 500 Hz on the 2 kHz bags
PUBLISH_EVERY = 4


def run_rotor(data, ekf_cfg, detector, ekf=None, publish_every: int = PUBLISH_EVERY) -> RotorRun:
    """``detector``: detector parameters (a dict) or a built detector (reset here). The filter
    steps through every sample; the detector sees the first and then every
    ``publish_every``-th estimate, as from the estimator node; the run's arrays hold those
    (published) samples only."""
    from ..detection.joint import detector_from_dict
    from ..estimation.ekf import ParameterEKF

    ekf = ekf or ParameterEKF(ekf_cfg)
    ekf.reset()
    det = detector_from_dict(detector) if isinstance(detector, dict) else detector
    det.reset()
    pub = np.arange(len(data.t)) % int(publish_every) == 0
    K = int(pub.sum())
    faults = [r.fault for r in det.rules]
    stat = {f: np.full(K, np.nan) for f in faults}
    level = {f: np.zeros(K, int) for f in faults}
    active = {f: np.zeros(K, bool) for f in faults}
    gated = {f: np.zeros(K, bool) for f in faults}
    est = {f: np.full(K, np.nan) for f in faults}
    sig = {f: np.full(K, np.nan) for f in faults}
    nis = np.full(K, np.nan)
    theta = np.full((K, ekf.nt), np.nan)
    tp = np.asarray(data.t, float)[pub]
    k = -1
    for i in range(len(data.t)):
        r = ekf.step(float(data.t[i]), data.y[i], data.u[i])
        if not pub[i]:
            continue
        k += 1
        nis[k] = r.nis
        theta[k] = r.z[ekf.nx:]
        e = {nm: (float(r.z[i]), float(r.sigma[i])) for i, nm in enumerate(r.names) if i >= ekf.nx}
        for s in det.step(float(tp[k]), e, r.nis):
            stat[s.fault][k] = s.statistic
            level[s.fault][k] = s.level
            active[s.fault][k] = s.active
            gated[s.fault][k] = s.gated
            est[s.fault][k] = s.estimate
            sig[s.fault][k] = s.sigma
    stamps = data.t0_ns + np.round(tp * 1e9).astype(np.int64)
    return RotorRun(tp, stamps, stat, level, active, gated, est, sig, nis, theta)


def alarmable_max(t, stat, gated, warmup: float, on_count: int) -> float:
    """Largest value the statistic held for ``on_count`` consecutive samples after ``warmup``
    (gated samples count as 0): the smallest threshold that raises no alarm."""
    v = np.where(np.isfinite(stat) & ~gated, stat, 0.0)
    w = v.copy()
    for j in range(1, on_count):
        w[j:] = np.minimum(w[j:], v[:-j])
        w[:j] = 0.0
    w = w[t - t[0] >= warmup]
    return float(w.max()) if w.size else math.nan


def calibrate_rotor(ekf_cfg, template: dict, fault_free, margin: float = 1.0, floors=None):
    """→ (detector params with calibrated C, info {fault: (max statistic, where)})."""
    from dataclasses import replace

    from ..detection.joint import CompositeDetector, JointRule, rules_from_params

    floors = dict(FLOORS if floors is None else floors)
    params = _with_C(template, {f: 1.0 for f in template["faults"]})   # placeholder
    rules = {r.fault: r for r in rules_from_params(params)}
    disabled = CompositeDetector([replace(r, C=math.inf, h=math.inf) for r in rules.values()])
    worst = {f: (0.0, None) for f in template["faults"]}
    for data in fault_free:
        rr = run_rotor(data, ekf_cfg, disabled)
        for f, r in rules.items():
            m = alarmable_max(rr.t, rr.stat[f], rr.gated[f], r.warmup, r.on_count)
            if math.isfinite(m) and m >= worst[f][0]:
                worst[f] = (m, getattr(data, "path", "?"))
    C = {}
    for f, r in rules.items():
        floor = floors.get(r.rule, 0.0) if isinstance(r, JointRule) else 0.0
        C[f] = max(worst[f][0] * (1.0 + margin), floor)
    return _with_C(template, C), worst


def _with_C(template: dict, C: dict) -> dict:
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in template.items()}
    for f, c in C.items():
        out[f]["C"] = float(c)
    return out


def rotor_detector_yaml(params: dict, provenance: dict) -> str:
    import yaml

    p = {k: (dict(v) if isinstance(v, dict) else v) for k, v in params.items()}
    for f in p["faults"]:
        c = p[f]["C"]
        p[f]["C"] = float(f"{c:.4g}")
    head = ["# Rotor detector thresholds written by 'fdi rotor calibrate' (re-run it; see docs/ROTOR.md)."]
    head += [f"# {k}: {v}" for k, v in provenance.items()]
    return "\n".join(head) + "\n" + yaml.safe_dump({"/**/detector": {"ros__parameters": p}},
                                                    sort_keys=False)


def first_alarm(rr: RotorRun, fault: str):
    k = np.flatnonzero(rr.active[fault])
    return float(rr.t[k[0]]) if k.size else None


def summary(rr: RotorRun, event_time: float = 0.5) -> dict:
    """Per fault: first alarm time, ERROR samples before / after ``event_time``, max statistic."""
    out = {}
    for f in rr.stat:
        pre = rr.t < event_time - 1e-12
        out[f] = {"first_alarm": first_alarm(rr, f),
                  "alarm_samples_before": int(rr.active[f][pre].sum()),
                  "alarm_samples_after": int(rr.active[f][~pre].sum()),
                  "max_stat_before": float(np.nanmax(np.where(rr.t[pre] >= 0.25, rr.stat[f][pre], np.nan)))
                  if pre.any() else math.nan,
                  "max_stat_after": float(np.nanmax(rr.stat[f][~pre])) if (~pre).any() else math.nan,
                  "min_stat_after": float(np.nanmin(rr.stat[f][~pre][5:])) if (~pre).sum() > 5 else math.nan}
    return out


__all__ = ["ROTOR_TEMPLATE", "PUBLISH_EVERY", "RotorRun", "run_rotor", "calibrate_rotor", "rotor_detector_yaml",
           "alarmable_max", "summary", "first_alarm"]
