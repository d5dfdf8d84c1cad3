"""Offline reference of the node pipeline (ROS-free): what estimator + detector must publish.

``offline_statuses(bag, estimator_params, detector_params)`` runs the offline evaluation
core of ``fdi eval`` (``fdi_ros.evaluation.runner.run``: ``ParameterEKF`` and ``Detector``
over ``read_actuator_bag`` data: the command of the same or latest earlier stamp, a
malformed command held, filter time from the first measurement, position ÷ α, rejected
samples skipped) with the node-side parameter merging (``build_config``/``build_detector``). It returns, per measurement stamp, each fault's level,
estimate and σ. ``alarm_intervals`` turns that into (first, last) stamp runs of ERROR. The
integration tests and ``fdi monitor`` compare the ROS result with it sample for sample.
"""
from __future__ import annotations

import math

import numpy as np


def offline_statuses(bag, estimator_params: dict, detector_params: dict, start_index: int = 0,
                     epoch_index: int | None = None):
    """→ list of (stamp_ns, {fault: (level, estimate, sigma)}) for every accepted sample.

    Runs ``fdi eval``'s core, :func:`fdi_ros.evaluation.runner.run`, over the bag (from
    measurement ``start_index`` on, with the time origin there: an estimator started
    mid-bag; ``epoch_index``: the measurement its time counts from, default ``start_index``)."""
    from dataclasses import replace

    from ..bagio.actuator_bag import read_actuator_bag
    from ..evaluation.runner import run
    from .detector import build_detector
    from .estimator import build_config

    data = read_actuator_bag(bag)
    cfg = build_config(dict(estimator_params))
    det, _ = build_detector(dict(detector_params))
    stamps = data.t0_ns + np.round(data.t * 1e9).astype(np.int64)
    if start_index or epoch_index:
        e = stamps[start_index if epoch_index is None else epoch_index]
        s = stamps[start_index:]
        data = replace(data, t=(s - e) / 1e9, n_m=data.n_m[start_index:],
                       s_m=data.s_m[start_index:], n_ref=data.n_ref[start_index:])
        stamps = s
    rr = run(data, cfg, det.rules)
    series = {r.fault: rr.series(r.param) for r in det.rules}
    out = []
    for k in range(len(rr.t)):
        if rr.rejected[k]:
            continue
        out.append((int(stamps[k]), {f: (int(rr.level[f][k]), float(m[k]), float(sg[k]))
                                     for f, (m, sg) in series.items()}))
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
