"""Offline reference of the node pipeline (ROS-free): what estimator + detector must publish.

``offline_statuses(bag, estimator_params, detector_params)`` runs ``ParameterEKF`` and
``Detector`` over ``read_actuator_bag`` data with exactly the node semantics: the command of
the same or latest earlier stamp, filter time measured from the first measurement
(``(stamp − first) / 1e9``), the measured position divided by α, rejected samples skipped
(no estimate, no detector step). It returns, per measurement stamp, each fault's level,
estimate and σ. ``alarm_intervals`` turns that into (first, last) stamp runs of ERROR. The
integration tests and ``fdi monitor`` compare the ROS result with it sample for sample.
"""
from __future__ import annotations

import math

import numpy as np


def offline_statuses(bag, estimator_params: dict, detector_params: dict, start_index: int = 0):
    """→ list of (stamp_ns, {fault: (level, estimate, sigma)}) for every accepted sample.

    ``start_index``: start the filter at that measurement (an estimator started mid-bag)."""
    from ..bagio.actuator_bag import read_actuator_bag
    from ..detection.detector import Detector
    from ..estimation.ekf import ParameterEKF, RejectedSample
    from .detector import build_detector
    from .estimator import build_config

    data = read_actuator_bag(bag)
    ekf = ParameterEKF(build_config(dict(estimator_params)))
    det: Detector = build_detector(dict(detector_params))
    alpha = float(getattr(getattr(ekf.model, "params", None), "alpha", 1.0))
    stamps = data.t0_ns + np.round(data.t * 1e9).astype(np.int64)
    out = []
    t_first = None
    for k in range(start_index, len(data.t)):
        st = int(stamps[k])
        if t_first is None:
            t_first = st
        u = data.n_ref[k]
        if not math.isfinite(u):
            continue
        try:
            r = ekf.step((st - t_first) / 1e9, [data.n_m[k], data.s_m[k] / alpha], [u])
        except RejectedSample:
            continue
        est = {n: (float(m), float(s)) for n, m, s in zip(r.names, r.z, r.sigma)}
        if r.reset:
            det.reset()
        res = det.step(st / 1e9, est, float(r.nis))
        out.append((st, {s.fault: (s.level, s.estimate, s.sigma) for s in res}))
    return out


def bag_stamps(bag) -> list:
    """Measurement stamps (ns) of a bag, in order."""
    from ..bagio.actuator_bag import read_actuator_bag

    d = read_actuator_bag(bag)
    return [int(s) for s in d.t0_ns + np.round(d.t * 1e9).astype(np.int64)]


def alarm_intervals(seq, level: int = 2) -> dict:
    """``seq``: [(stamp_ns, {fault: level or (level, ...)})] in stamp order →
    {fault: [(first_stamp, last_stamp), …]} for runs at ``level`` or above (ERROR by default,
    STALE excluded)."""
    out: dict = {}
    open_: dict = {}
    prev: dict = {}
    for st, faults in seq:
        for f, v in faults.items():
            lv = v[0] if isinstance(v, tuple) else v
            out.setdefault(f, [])
            on = level <= lv < 3
            if on and f not in open_:
                open_[f] = st
            elif not on and f in open_:
                out[f].append((open_.pop(f), prev[f]))
            prev[f] = st
    for f, st0 in open_.items():
        out[f].append((st0, prev[f]))
    return out
