"""Episode scoring of alarms in continuous operation: per fault episode detected or not, its
delay and its time to clear, and false alarms as samples and as episodes per hour.

A run is a time axis ``t`` (s, from the first sample), per fault a boolean alarm sequence
(the detector's ``active``) and the ground-truth episodes (:func:`fdi_ros.bagio.actuator_bag.
fault_episodes`: kind -> list of {onset, end, size, tags}; a fault is present on [onset, end)).
Definitions (docs/CONTINUOUS.md):

- **detected**: an alarm of that fault at a sample in [onset, end + ``detect_grace``];
  **delay** = time of the first such sample − onset.
- **clear time**: from the fault's end to the first sample at or after the end from which
  that fault's alarm stays off for ``settle`` s (or to the run's end, or to the next episode
  of the fault). ``cleared`` is False if the alarm is still on when the run ends or the next
  episode begins, None if the run ends less than ``settle`` after the fault's end. Reported
  for detected episodes.
- **false-alarm samples** of fault X: alarm samples of X outside every X episode's
  [onset, end + ``clear_grace``]; the **fault-free samples** are all samples outside those
  windows. A **false-alarm episode** is a maximal run of such samples; per hour = their count
  ÷ the run's duration in hours (the whole run, fault episodes included).
- **wrong isolation**: false-alarm samples of X that fall inside another fault's window.

Each false-alarm episode is labelled with what preceded it (a load's removal or onset, a
reference move, another fault) so a detector designer can see the cause. ROS-free.
"""
from __future__ import annotations

import math

import numpy as np

FAULTS = ("actuator_current", "position_sensor")


def _runs(mask: np.ndarray):
    """(start, stop) index pairs (stop exclusive) of the maximal True runs of ``mask``."""
    m = np.asarray(mask, bool)
    if not m.size:
        return []
    d = np.diff(np.concatenate(([0], m.view(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _window_mask(t, eps, after: float):
    m = np.zeros(len(t), bool)
    for e in eps:
        m |= (t >= e["onset"] - 1e-9) & (t <= e["end"] + after + 1e-9)
    return m


def _cause(t_start: float, loads, moves, others, lookback: float) -> str:
    """What happened in the ``lookback`` s before (or at) a false alarm's start."""
    lo, hi = t_start - lookback, t_start + 1e-9
    if any(lo <= e["end"] <= hi for e in loads):
        return "load_removal"
    if any(lo <= e["onset"] <= hi for e in loads):
        return "load_onset"
    if any(e["onset"] - 1e-9 <= t_start <= e["end"] + lookback for e in others):
        return "other_fault"
    if any(lo <= m <= hi for m in moves):
        return "reference_move"
    if any(e["onset"] <= t_start <= e["end"] for e in loads):
        return "during_load"
    return "other"


def score_fault(t, active, episodes, other_episodes=(), loads=(), moves=(),
                detect_grace: float = 0.05, clear_grace: float = 0.2, settle: float = 0.1,
                cause_lookback: float = 1.0) -> dict:
    """Score one fault's alarm sequence ``active`` against its ``episodes`` (see the module
    docstring); ``other_episodes``: the other faults' episodes (wrong isolation), ``loads``
    and ``moves`` (reference move times) only label false alarms."""
    t = np.asarray(t, float)
    act = np.asarray(active, bool)
    if t.ndim != 1 or act.shape != t.shape:
        raise ValueError(f"alarm sequence has shape {act.shape}, the time axis {t.shape}")
    for nm, v in (("detect_grace", detect_grace), ("clear_grace", clear_grace), ("settle", settle)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{nm} must be a non-negative number of seconds, got {v!r}")
    K = len(t)
    dt = float(np.median(np.diff(t))) if K > 1 else 0.0
    duration = (float(t[-1] - t[0]) + dt) if K else 0.0
    n_settle = max(1, int(round(settle / dt))) if dt > 0 else 1
    eps = sorted(episodes, key=lambda e: e["onset"])
    out_eps = []
    for i, e in enumerate(eps):
        on, end = float(e["onset"]), float(e["end"])
        nxt = float(eps[i + 1]["onset"]) if i + 1 < len(eps) else math.inf
        win = (t >= on - 1e-9) & (t <= end + detect_grace + 1e-9)
        hit = np.flatnonzero(act & win)
        first = float(t[hit[0]]) if hit.size else None
        rec = {"onset": on, "end": end, "size": e.get("size"), "tags": list(e.get("tags", ())),
               "detected": first is not None, "first_alarm": first,
               "delay": None if first is None else round(first - on, 6),
               "clear_time": None, "cleared": None}
        if first is not None:
            k0 = k = int(np.searchsorted(t, end - 1e-9))
            stop = min(K, int(np.searchsorted(t, nxt - 1e-9)))
            cleared = None
            while k < stop:
                if act[k]:
                    k += 1
                    continue
                j = k
                while j < stop and not act[j] and j - k < n_settle:
                    j += 1
                if j - k >= n_settle or j == stop:   # off for `settle`, or until next/end
                    cleared = k
                    break
                k = j
            if cleared is not None:
                rec["cleared"] = True
                rec["clear_time"] = round(max(float(t[cleared]) - end, 0.0), 6)
            elif stop == K and K - k0 < n_settle:
                rec["cleared"] = None      # the run ends before the alarm could clear
            else:
                rec["cleared"] = False
        out_eps.append(rec)

    own = _window_mask(t, eps, clear_grace)
    other = _window_mask(t, other_episodes, clear_grace)
    fa = act & ~own
    fa_eps = []
    for a, b in _runs(fa):
        fa_eps.append({"start": round(float(t[a]), 6), "stop": round(float(t[b - 1]), 6),
                       "samples": int(b - a),
                       "cause": _cause(float(t[a]), loads, moves, other_episodes, cause_lookback)})
    hours = duration / 3600.0
    return {
        "episodes": out_eps,
        "n_episodes": len(out_eps),
        "n_detected": sum(1 for r in out_eps if r["detected"]),
        "false_alarm_samples": int(fa.sum()),
        "fault_free_samples": int((~own).sum()),
        "false_alarm_episodes": fa_eps,
        "n_false_alarm_episodes": len(fa_eps),
        "false_alarm_episodes_per_hour": (len(fa_eps) / hours) if hours > 0 else None,
        "wrong_isolation_samples": int((fa & other).sum()),
        "duration_s": round(duration, 6),
    }


def score_run(t, active: dict, episodes: dict, moves=(), **kw) -> dict:
    """:func:`score_fault` for every fault in ``active`` (fault -> alarm sequence) against
    ``episodes`` (kind -> list, as :func:`fault_episodes` returns; ``load`` labels false
    alarms). Faults without an episode list have no episodes (every alarm is false)."""
    loads = episodes.get("load", [])
    out = {}
    for f, act in active.items():
        others = [e for g, eps in episodes.items() if g != f and g != "load" for e in eps]
        out[f] = score_fault(t, act, episodes.get(f, []), others, loads, moves, **kw)
    return out


def _pct(v, q):
    return float(np.percentile(v, q)) if len(v) else None


def summarize(runs: list, select=None) -> dict:
    """Totals over runs (each a :func:`score_run` result): per fault the episodes detected
    (count, fraction), delay median/p95/max, clear time median/p95/max and episodes not
    cleared, false-alarm samples and their fraction of fault-free samples, false-alarm
    episodes, hours and episodes per hour, wrong-isolation samples, false alarms by cause.
    ``select(episode) -> bool`` restricts the episode statistics (e.g. same-sign ones)."""
    out = {}
    faults = []
    for r in runs:
        faults += [f for f in r if f not in faults]
    for f in faults:
        rs = [r[f] for r in runs if f in r]
        eps = [e for r in rs for e in r["episodes"] if select is None or select(e)]
        det = [e for e in eps if e["detected"]]
        delays = np.array([e["delay"] for e in det], float)
        clears = np.array([e["clear_time"] for e in det if e["cleared"]], float)
        fa = sum(r["false_alarm_samples"] for r in rs)
        ff = sum(r["fault_free_samples"] for r in rs)
        n_fa = sum(r["n_false_alarm_episodes"] for r in rs)
        hours = sum(r["duration_s"] for r in rs) / 3600.0
        causes: dict = {}
        for r in rs:
            for e in r["false_alarm_episodes"]:
                causes[e["cause"]] = causes.get(e["cause"], 0) + 1
        out[f] = {
            "episodes": len(eps), "detected": len(det),
            "detection_rate": (len(det) / len(eps)) if eps else None,
            "delay_median": _pct(delays, 50), "delay_p95": _pct(delays, 95),
            "delay_max": float(delays.max()) if delays.size else None,
            "clear_median": _pct(clears, 50), "clear_p95": _pct(clears, 95),
            "clear_max": float(clears.max()) if clears.size else None,
            "not_cleared": sum(1 for e in det if e["cleared"] is False),
            "false_alarm_samples": int(fa), "fault_free_samples": int(ff),
            "false_alarm_fraction": (fa / ff) if ff else None,
            "false_alarm_episodes": int(n_fa), "hours": hours,
            "false_alarm_episodes_per_hour": (n_fa / hours) if hours > 0 else None,
            "wrong_isolation_samples": int(sum(r["wrong_isolation_samples"] for r in rs)),
            "false_alarm_causes": dict(sorted(causes.items())),
        }
    return out


def _f(v, fmt, unit=""):
    return "n/a" if v is None else f"{v:{fmt}}{unit}"


def format_summary(summary: dict, indent: str = "  ") -> str:
    """A few text lines per fault from :func:`summarize` (or one run's totals)."""
    lines = []
    for f, s in summary.items():
        rate = _f(None if s["detection_rate"] is None else 100 * s["detection_rate"], ".1f", " %")
        fr = _f(None if s["false_alarm_fraction"] is None else 100 * s["false_alarm_fraction"], ".3f", " %")
        cm = "n/a" if s["clear_max"] is None else f"{s['clear_max']:.2f} s"
        if s["not_cleared"]:
            cm += f" ({s['not_cleared']} not cleared)"
        lines.append(
            f"{indent}{f:<17} episodes {s['detected']}/{s['episodes']} detected ({rate}); delay median "
            f"{_f(s['delay_median'], '.3f', ' s')}, p95 {_f(s['delay_p95'], '.3f', ' s')}; clear p95 "
            f"{_f(s['clear_p95'], '.2f', ' s')}, max {cm}")
        causes = ", ".join(f"{k} {v}" for k, v in s["false_alarm_causes"].items()) or "none"
        lines.append(
            f"{indent}{'':<17} false alarms: {s['false_alarm_samples']}/{s['fault_free_samples']} samples "
            f"({fr}), {s['false_alarm_episodes']} episodes in {s['hours']:.3f} h = "
            f"{_f(s['false_alarm_episodes_per_hour'], '.1f')} per hour (causes: {causes}); wrong isolation "
            f"{s['wrong_isolation_samples']}")
    return "\n".join(lines)


def legacy_score(t, active: dict, episodes: dict, grace: float = 0.05) -> dict:
    """The fields of :func:`fdi_ros.evaluation.runner.score` (first detection, delay, alarm
    intervals, false-alarm and wrong-isolation samples) for runs with several episodes per
    fault: windows are the union of the episodes' [onset, end + grace]; first detection and
    delay are the first episode's. ``runner.score`` is its one-episode case."""
    from .runner import intervals
    t = np.asarray(t, float)
    masks = {f: _window_mask(t, episodes.get(f, []), grace) for f in active}
    out = {}
    for f, act in active.items():
        act = np.asarray(act, bool)
        eps = sorted(episodes.get(f, []), key=lambda e: e["onset"])
        others = np.zeros(len(t), bool)
        for g, m in masks.items():
            if g != f:
                others |= m
        first = None
        if eps:
            w = (t >= eps[0]["onset"] - 1e-9) & (t <= eps[0]["end"] + grace + 1e-9)
            hit = np.flatnonzero(act & w)
            first = float(t[hit[0]]) if hit.size else None
        own = masks[f]
        out[f] = {
            "present": bool(eps),
            "onset": float(eps[0]["onset"]) if eps else None,
            "first_detection": first,
            "delay": None if first is None else round(first - eps[0]["onset"], 6),
            "detected": first is not None,
            "alarms": intervals(t, act),
            "false_alarm_samples": int(np.sum(act & ~own)),
            "wrong_isolation_samples": int(np.sum(act & ~own & others)),
            "fault_free_samples": int(np.sum(~own)),
        }
    return out
