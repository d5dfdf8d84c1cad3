"""Threshold calibration from fault-free runs (the seed's rule, with a stated margin).

For each monitored fault, C is the smallest multiplier that no fault-free sample exceeds,
times ``1 + margin``: the runs are made with the alarm disabled (C = ∞), the largest
decision statistic over all fault-free samples after a short warm-up is taken, and the
margin is added. The result is written as the detector node's YAML parameter file, with the
provenance (estimator preset, seeds, margin, the maxima) in comments. Calibration seeds are
kept apart from evaluation seeds by the callers (``fdi calibrate`` uses seeds from 1000 up,
``fdi eval --monte-carlo`` from 0 up).
"""
from __future__ import annotations

import math
from dataclasses import replace

import yaml

from ..detection.detector import FAULTS, RULES_WITH_C, FaultRule
from ..detection.steps import SETTINGS as STEPS_SETTINGS
from ..evaluation.runner import max_statistics, run

DEFAULT_RULES = {
    "threshold": {},
    "rebase": {"nis_gate": 40.0, "hold": 3, "tau": 0.0},
    "cusum": {"k": 0.5},
    "load_baseline": {"tau": 0.2, "load_margin": 1.0, "load_clear": 0.5, "direction": 1},
}


def rules_from_template(params: dict) -> list[FaultRule]:
    """Rules from a detector template (a detector YAML's parameters, C optional)."""
    from ..detection.detector import rules_from_params
    from ..estimation.config import _unflatten
    d = _unflatten(dict(params))
    for f in d.get("faults", []):
        if isinstance(d.get(f), dict):
            d[f].setdefault("C", 1.0)  # placeholder; calibrate() measures it
    return rules_from_params(d)


def mark_ambiguity(rules: list[FaultRule], model) -> list[str]:
    """On a model whose load and current-fault steps give the same signal (a rigid gear:
    ``model.rigid_load_factor`` > 0), set ``ambiguous_load`` on every rule of the current
    fault f_a that lacks it, so its alarms read "actuator current or load: ambiguous" with
    both candidates. Returns the faults changed (in place)."""
    k = float(getattr(model, "rigid_load_factor", 0.0))
    changed = []
    for r in rules if k > 0 else ():
        if r.param == "f_a" and r.ambiguous_load <= 0 and r.rule in ("threshold", "load_baseline"):
            r.ambiguous_load = k
            changed.append(r.fault)
    return changed


def template_rules(rule: str, settings: dict | None = None) -> list[FaultRule]:
    s = dict(DEFAULT_RULES[rule])
    s.update(settings or {})
    out = []
    for fault in FAULTS:
        d = dict(s, rule=rule)
        d.setdefault("C", 1.0)  # placeholder; calibrate() disables the alarm while measuring
        out.append(FaultRule.from_dict(fault, d))
    return out


def _usable_gates(rules, ekf_cfg):
    """(rules, notes): a command gate on a name the estimator does not estimate (EKF-L has
    no n_f) is removed from its rule, and a note says so."""
    from ..estimation.ekf import ParameterEKF
    names = set(ParameterEKF(ekf_cfg).names)
    notes, kept = [], []
    for r in rules:
        if r.step_gate > 0 and r.step_gate_param not in names:
            notes.append(f"{r.fault}: the command gate watches {r.step_gate_param!r}, which "
                         f"{ekf_cfg.preset or 'this estimator'} does not estimate: gate removed")
            r = replace(r, step_gate=0.0, step_gate_param="", step_hold=0)
        kept.append(r)
    return kept, notes


def _thresholds(rules, worst: dict, margin: float, run_max: list, notes: list) -> list:
    """The seed's rule, C (or h) = the largest fault-free statistic × (1 + margin), for every
    rule but ``steps``: its statistic is a booked fault [θ's unit] and its C the smallest
    booked fault that alarms, so the template's C is kept and ``notes`` say how many of the
    fault-free runs would alarm with it."""
    out = []
    for r in rules:
        if r.rule == "steps":
            n = sum(1 for m in run_max if m.get(r.fault, 0.0) > r.C)
            notes.append(f"{r.fault}: rule steps keeps C = {r.C:g} (the smallest booked fault "
                         f"that alarms); the largest fault-free statistic was "
                         f"{worst[r.fault]:.3g}, and {n} of {len(run_max)} fault-free runs would "
                         f"alarm with this C")
            out.append(r)
        else:
            level = worst[r.fault] * (1.0 + margin)
            out.append(replace(r, C=level) if r.rule != "cusum" else replace(r, h=level))
    return out


def calibrate(ekf_cfg, rules: list[FaultRule], fault_free_data, margin: float = 0.1,
              warmup: float = 0.1, progress=None) -> tuple[list[FaultRule], dict]:
    """Return rules with calibrated C (or h for CUSUM) and the per-fault maxima seen.

    A command gate on a name the estimator does not estimate (EKF-L has no n_f) is removed
    from the rules, and ``info["notes"]`` says so."""
    rules, notes = _usable_gates(rules, ekf_cfg)
    disabled = [replace(r, C=math.inf, h=math.inf) for r in rules]
    worst = {r.fault: 0.0 for r in rules}
    where = {r.fault: None for r in rules}
    on_count = {r.fault: r.on_count for r in rules}
    run_max = []
    for data in fault_free_data:
        rr = run(data, ekf_cfg, disabled)
        mx = max_statistics(rr, warmup, on_count)
        run_max.append(mx)
        for f, v in mx.items():
            if math.isfinite(v) and v > worst[f]:
                worst[f] = v
                where[f] = getattr(getattr(data, "scenario", None), "name", None) or getattr(data, "path", "?")
        if progress:
            progress()
    out = _thresholds(rules, worst, margin, run_max, notes)
    return out, {"max_statistic": worst, "worst_run": where, "notes": notes}


def detector_yaml(rules: list[FaultRule], *, hardware_id="industrial_actuator", stale_timeout=1.0,
                  provenance: dict | None = None, node="detector") -> str:
    params = {"hardware_id": hardware_id, "stale_timeout": stale_timeout,
              "faults": [r.fault for r in rules]}
    for r in rules:
        sec = {"param": r.param, "label": r.label, "unit": r.unit, "rule": r.rule,
               "on_count": r.on_count, "off_count": r.off_count, "warn_fraction": r.warn_fraction}
        if r.rule in RULES_WITH_C:
            sec["C"] = round(float(r.C), 4)
        sec["direction"] = r.direction
        sec["hold"] = r.hold
        if r.step_gate > 0:
            sec.update(step_gate_param=r.step_gate_param, step_gate=r.step_gate,
                       step_hold=r.step_hold)
        if r.rule == "cusum":
            sec.update(k=r.k, h=round(float(r.h), 4))
        if r.rule == "rebase":
            sec.update(nis_gate=r.nis_gate, tau=r.tau)
        elif r.rule == "load_baseline":
            sec.update(tau=r.tau, load_margin=r.load_margin, load_clear=r.load_clear)
            if r.nis_gate:
                sec["nis_gate"] = r.nis_gate
        elif r.nis_gate:
            sec["nis_gate"] = r.nis_gate
        if r.rule == "level" and r.tau > 0:
            sec["tau"] = r.tau
        if r.rule == "offset":
            sec.update(tau=r.tau, clear_fraction=r.clear_fraction)
        if r.rule == "steps":
            sec.update(tau=r.tau, **{k: getattr(r, k) for k in STEPS_SETTINGS})
            sec["sat_demand"] = list(r.sat_demand)
        if r.ambiguous_load > 0:
            sec["ambiguous_load"] = r.ambiguous_load
        sec["warmup"] = r.warmup
        params[r.fault] = sec
    head = ["# Detector thresholds written by 'fdi calibrate' (do not edit by hand; re-run it)."]
    node = "/**/" + node if not node.startswith("/") else node
    for k, v in (provenance or {}).items():
        head.append(f"# {k}: {v}")
    return "\n".join(head) + "\n" + yaml.safe_dump({node: {"ros__parameters": params}}, sort_keys=False)


# ------------------------------------------------------------------ how much data is enough
def required_samples(p: float, delta: float) -> int:
    """Independent fault-free samples needed so that a threshold at their maximum has a
    per-sample false-alarm rate ≤ ``p`` with confidence ``1 − δ``.

    Order-statistic argument: if a new sample's statistic exceeds the maximum of n i.i.d.
    earlier ones with probability p, then all n stayed below the (1 − p)-quantile with
    probability (1 − p)ⁿ; demanding (1 − p)ⁿ ≤ δ gives ``n ≥ ln δ / ln(1 − p)``
    (p = 1e-4, δ = 0.05: 29 956 samples)."""
    if not (0.0 < p < 1.0):
        raise ValueError(f"false-alarm rate p must be in (0, 1), got {p!r}")
    if not (0.0 < delta < 1.0):
        raise ValueError(f"confidence δ must be in (0, 1), got {delta!r}")
    return int(math.ceil(math.log(delta) / math.log1p(-p)))


def run_statistics(data, ekf_cfg, rules, warmup: float = 0.1, on_count=None) -> dict:
    """One fault-free run with the alarms disabled: per fault its largest statistic that
    could alarm (:func:`max_statistics`), the samples after the warm-up and their effective
    number (the statistic's autocorrelation, :func:`effective_samples`). Module-level and
    dependent on its arguments only, so it runs the same in a process pool or on Dask."""
    import numpy as np

    from ..identification.diagnostics import effective_samples
    disabled = [replace(r, C=math.inf, h=math.inf) for r in rules]
    rr = run(data, ekf_cfg, disabled)
    oc = on_count or {r.fault: r.on_count for r in rules}
    mx = max_statistics(rr, warmup, oc)
    m = rr.t >= warmup
    n_eff = {}
    for f, s in rr.stat.items():
        v = s[m]
        v = v[np.isfinite(v)]
        n_eff[f] = effective_samples(v) if v.size else 0.0
    name = getattr(getattr(data, "scenario", None), "name", None) or getattr(data, "path", "?")
    return {"name": str(name), "max": mx, "samples": int(m.sum()), "n_eff": n_eff}


def _run_statistics_job(args):
    return run_statistics(*args)


def calibrate_parallel(ekf_cfg, rules: list[FaultRule], fault_free_data, margin: float = 0.1,
                       warmup: float = 0.1, scheduler=None, jobs: int = 0, progress=None):
    """:func:`calibrate` with the runs spread over local cores or a Dask cluster
    (:func:`fdi_ros.tools.common.parallel_map`): the same thresholds, plus per fault the
    samples and effective samples seen (``info["samples"]``, ``info["n_eff"]``)."""
    from ..tools.common import parallel_map
    rules, notes = _usable_gates(rules, ekf_cfg)
    oc = {r.fault: r.on_count for r in rules}
    jobs_ = [(d, ekf_cfg, rules, warmup, oc) for d in fault_free_data]
    per_run = parallel_map(_run_statistics_job, jobs_, scheduler=scheduler, jobs=jobs,
                           progress=progress)
    worst = {r.fault: 0.0 for r in rules}
    where = {r.fault: None for r in rules}
    n_eff = {r.fault: 0.0 for r in rules}
    samples = 0
    for pr in per_run:
        samples += pr["samples"]
        for f, v in pr["max"].items():
            n_eff[f] += pr["n_eff"].get(f, 0.0)
            if math.isfinite(v) and v > worst[f]:
                worst[f], where[f] = v, pr["name"]
    out = _thresholds(rules, worst, margin, [pr["max"] for pr in per_run], notes)
    return out, {"max_statistic": worst, "worst_run": where, "notes": notes,
                 "samples": samples, "n_eff": n_eff, "per_run": per_run}


def run_exceedance_bound(n_runs: int, delta: float) -> float:
    """The largest of ``n_runs`` independent run maxima bounds the probability q that a new
    run of the same kind exceeds it: with confidence 1 − δ, q ≤ 1 − δ^(1/n). A bound per
    run, not per sample: the fault-free statistic's tail comes from events (reference steps
    into the current limit, load onsets and removals), one or a few per run, so it is the
    number of such runs, not of samples, that says how well the tail was seen."""
    if n_runs < 1:
        return 1.0
    return 1.0 - delta ** (1.0 / n_runs)


def sufficiency(info: dict, p: float, delta: float) -> list[tuple[str, bool, str]]:
    """Per fault: (fault, enough, sentence) comparing the effective samples seen with
    :func:`required_samples` for the stated per-sample false-alarm rate p at confidence 1 − δ."""
    need = required_samples(p, delta)
    out = []
    for f, ne in info["n_eff"].items():
        ok = ne >= need
        claim = (1.0 - delta ** (1.0 / ne)) if ne >= 1 else 1.0
        out.append((f, ok, f"{f}: {info['samples']} fault-free samples after warm-up, "
                           f"{ne:.0f} effective (autocorrelation of the statistic); a per-sample "
                           f"false-alarm rate ≤ {p:g} at {100 * (1 - delta):.0f} % confidence needs "
                           f"≥ {need} effective samples (n ≥ ln δ / ln(1 − p)); these data support "
                           f"p ≤ {claim:.2g}"))
    runs = info.get("per_run") or []
    if runs:
        q = run_exceedance_bound(len(runs), delta)
        for f in info["n_eff"]:
            top = sorted((r["max"].get(f, math.nan) for r in runs), reverse=True)[:3]
            out.append((f, True, f"{f}: per run: the largest of {len(runs)} fault-free runs' maxima "
                                 f"(top three {', '.join(f'{v:.3g}' for v in top)}) is exceeded by a new "
                                 f"run of the same kind with probability ≤ {q:.2g} at "
                                 f"{100 * (1 - delta):.0f} % confidence (1 − δ^(1/n)); the tail of the "
                                 f"statistic comes from events — load removals, steps into the "
                                 f"current limit — so record many of each kind the machine sees"))
    return out
