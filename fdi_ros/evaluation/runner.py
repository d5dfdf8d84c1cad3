"""Offline evaluation: run estimator and detector over a data set and score the alarms.

``run(data, ekf_cfg, rules)`` feeds a bag's (or a simulation's) samples through the same
:class:`ParameterEKF` and :class:`Detector` the nodes use and returns per-sample arrays.
``score(run, windows)`` turns alarms into what the benchmark asks: first detection time,
delay after onset, alarm intervals, false-alarm samples (alarms for a fault outside its own
window, the window being onset … end + ``grace``) and wrong-isolation samples (alarms for a
fault while only the *other* fault is present). Times are seconds from the first sample.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..detection.detector import Detector, FaultRule
from ..detection.steps import DEMAND_ESTIMATES
from ..estimation.config import EKFConfig
from ..estimation.ekf import ParameterEKF, RejectedSample

FAULT_KEYS = ("actuator_current", "position_sensor")


@dataclass
class RunResult:
    t: np.ndarray
    names: tuple
    z: np.ndarray            # (K, n) estimates (NaN on rejected samples)
    sigma: np.ndarray        # (K, n)
    nis: np.ndarray          # (K,)
    stat: dict               # fault -> (K,) decision statistic
    threshold: dict          # fault -> (K,)
    active: dict             # fault -> (K,) bool
    level: dict              # fault -> (K,) int
    rejected: np.ndarray     # (K,) bool
    params: dict = field(default_factory=dict)  # fault -> parameter name
    gated: dict = field(default_factory=dict)   # fault -> (K,) bool: alarm start blocked
    bound: dict = field(default_factory=dict)   # fault -> (K,) alarm bound on the estimate (its unit)
    rules: dict = field(default_factory=dict)   # fault -> rule name

    def series(self, name: str):
        i = self.names.index(name)
        return self.z[:, i], self.sigma[:, i]


def measurement_arrays(data, alpha: float):
    """(t, Y, U) from an :class:`ActuatorData` or a :class:`SimResult`; position ÷ α."""
    if hasattr(data, "n_m_meas"):
        n_m, s_m, n_ref = data.n_m_meas, data.s_m_meas, data.n_ref
    else:
        n_m, s_m, n_ref = data.n_m, data.s_m, data.n_ref
    Y = np.stack([n_m, s_m / alpha], axis=1)
    return np.asarray(data.t, float), Y, np.asarray(n_ref, float)[:, None]


def run(data, ekf_cfg: EKFConfig, rules: list[FaultRule], ekf: ParameterEKF | None = None) -> RunResult:
    ekf = ekf or ParameterEKF(ekf_cfg)
    ekf.reset()
    det = Detector(rules)
    alpha = float(ekf_cfg.plant.get("alpha", 0.978))
    t, Y, U = measurement_arrays(data, alpha)
    K, n = len(t), ekf.n
    z = np.full((K, n), np.nan)
    sg = np.full((K, n), np.nan)
    nis = np.full(K, np.nan)
    rej = np.zeros(K, bool)
    stat = {r.fault: np.full(K, np.nan) for r in rules}
    thr = {r.fault: np.full(K, np.nan) for r in rules}
    act = {r.fault: np.zeros(K, bool) for r in rules}
    lvl = {r.fault: np.zeros(K, int) for r in rules}
    gtd = {r.fault: np.zeros(K, bool) for r in rules}
    bnd = {r.fault: np.full(K, np.nan) for r in rules}

    def record(k, statuses):
        for s in statuses:
            stat[s.fault][k] = s.statistic
            thr[s.fault][k] = s.threshold
            act[s.fault][k] = s.active
            lvl[s.fault][k] = s.level
            gtd[s.fault][k] = s.gated
            bnd[s.fault][k] = s.bound

    # the compiled whole-stream loop when the data allow it (clean, increasing, no guard or
    # bounds; equal to stepping, tested); otherwise the checked per-sample loop
    batch = ekf.run_arrays(t, Y, U)
    if batch is not None:
        z[:], sg[:], nis[:] = batch[0], batch[1], batch[2]
        wanted = ({r.param for r in rules} | {r.step_gate_param for r in rules if r.step_gate > 0}
                  | {n for r in rules if r.rule == "steps" and r.sat_demand for n in DEMAND_ESTIMATES})
        cols = [(nm, i) for i, nm in enumerate(ekf.names) if nm in wanted]
        for k in range(K):
            zk, sk = z[k], sg[k]
            record(k, det.step(float(t[k]), {nm: (float(zk[i]), float(sk[i])) for nm, i in cols},
                               float(nis[k])))
    else:
        u_last = None
        for k in range(K):
            u = U[k] if np.all(np.isfinite(U[k])) else u_last  # a missing command is held
            if u is None:
                rej[k] = True
                continue
            u_last = u
            try:
                res = ekf.step(float(t[k]), Y[k], u)
            except RejectedSample:
                rej[k] = True
                continue
            z[k], sg[k], nis[k] = res.z, res.sigma, res.nis
            est = {nm: (float(res.z[i]), float(res.sigma[i])) for i, nm in enumerate(res.names)}
            record(k, det.step(float(t[k]), est, res.nis))
    return RunResult(t=t, names=ekf.names, z=z, sigma=sg, nis=nis, stat=stat, threshold=thr,
                     active=act, level=lvl, rejected=rej, params={r.fault: r.param for r in rules},
                     gated=gtd, bound=bnd, rules={r.fault: r.rule for r in rules})


def intervals(t: np.ndarray, active: np.ndarray) -> list:
    """Alarm intervals [[t_on, t_off], …] (t_off = last alarmed sample)."""
    out = []
    k = 0
    K = len(t)
    while k < K:
        if active[k]:
            j = k
            while j + 1 < K and active[j + 1]:
                j += 1
            out.append([round(float(t[k]), 6), round(float(t[j]), 6)])
            k = j + 1
        else:
            k += 1
    return out


def score(rr: RunResult, windows: dict, grace: float = 0.05) -> dict:
    """Score alarms against the fault windows (onset, end) of each fault (None = absent): the
    one-episode case of :func:`fdi_ros.evaluation.episodes.legacy_score`."""
    from .episodes import legacy_score

    eps = {f: [] if w is None else [{"onset": w[0], "end": w[1]}] for f, w in windows.items()}
    return legacy_score(rr.t, rr.active, eps, grace)


def format_score(name: str, sc: dict) -> str:
    lines = [f"{name}:"]
    for f, s in sc.items():
        if s["present"]:
            det = (f"detected {s['first_detection']:.2f} s (delay {s['delay']:.2f} s)"
                   if s["detected"] else "NOT detected")
        else:
            det = "absent"
        al = ", ".join(f"{a:.2f}–{b:.2f}" for a, b in s["alarms"]) or "none"
        lines.append(f"  {f:<17} {det}; alarms {al}; false-alarm samples {s['false_alarm_samples']}, "
                     f"wrong isolation {s['wrong_isolation_samples']}")
    return "\n".join(lines)


def max_statistics(rr: RunResult, warmup: float = 0.0, on_count: dict | None = None) -> dict:
    """Largest decision statistic per fault over the run (after ``warmup`` seconds) that
    could raise an alarm: samples where a start is gated count as zero, and with
    persistence ``on_count[f] = n`` the statistic is the running minimum over n samples
    (an alarm needs n consecutive exceedances)."""
    m = rr.t >= warmup
    out = {}
    for f, s in rr.stat.items():
        v = np.where(np.isfinite(s), s, 0.0)
        g = rr.gated.get(f)
        if g is not None:
            v = np.where(g, 0.0, v)
        n = (on_count or {}).get(f, 1)
        if n > 1:
            w = v.copy()
            for j in range(1, n):
                w[j:] = np.minimum(w[j:], v[:-j])
                w[:j] = 0.0
            v = w
        v = v[m]
        out[f] = float(v.max()) if v.size else math.nan
    return out
