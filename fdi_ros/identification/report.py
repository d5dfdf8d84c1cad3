"""What ``fdi identify`` tells the user and writes: the parameter table, fit quality, YAML, figure.

- :func:`quality`: the identified predictor's innovations on the recordings, tested for
  whiteness and NIS consistency (:mod:`.diagnostics`).
- :func:`format_report`: the parameter table (prior, estimate, 95 % interval, status and why),
  the near-singular directions of the Jacobian, and the fit-quality lines.
- :func:`estimator_yaml`: an estimator parameter file in the format of
  ``config/ekf_nl.yaml``: the base preset's tuning with ``plant.*`` set to the identified
  values and ``R`` / ``input_noise_std`` from the identified noise levels
  (``R = diag(σ_n², (σ_s/α)²)``, ``input_noise_std = σ_d``), provenance in comments.
- :func:`plot_fit`: measured versus simulated outputs (the identified model run free from
  the recorded command, with the load profile the predictor reconstructed) and the
  innovations' autocorrelation with its 95 % band.
"""
from __future__ import annotations

import math
import os

import numpy as np
import yaml

from . import predictor as pr
from .diagnostics import nis_band, normalised, whiteness
from .parameters import MEANING


def quality(prob, result) -> dict:
    values = {p.name: p.value for p in result.params}
    out = prob.run(values, result.sigma)
    inn = np.concatenate([I[prob.k0:] for I, _, _ in out])
    S3 = np.concatenate([S[prob.k0:] for _, S, _ in out])
    _, nis = prob.nll_terms(out)
    e = normalised(inn, S3)
    return {"whiteness": {"n_m": whiteness(e[:, 0]), "s_m": whiteness(e[:, 1])},
            "nis": nis_band(nis), "samples": int(len(nis)), "runs": out}


def _fmt(v):
    return "—" if v is None or not math.isfinite(v) else f"{v:.4g}"


def format_report(result, q: dict | None = None) -> str:
    lines = [f"{'parameter':<8} {'prior':>10} {'estimate':>10} {'95 % interval':>23}  status",
             "-" * 78]
    for p in result.params + result.noise:
        ci = f"[{_fmt(p.lo)}, {_fmt(p.hi)}]" if p.status == "identified" else ""
        st = p.status + (f" ({p.note})" if p.note and p.status != "structural" else "")
        if p.status == "structural":
            st = "held at prior: structurally unidentifiable (" + p.note.split(":")[0] + ")"
        lines.append(f"{p.name:<8} {_fmt(p.prior):>10} {_fmt(p.value):>10} {ci:>23}  {st}")
    lines.append("")
    held = [p.name for p in result.params if p.status == "not identifiable"]
    if held:
        lines.append(f"NOT identifiable from these recordings, kept at their prior: {', '.join(held)}")
    for ratio, load in result.singular_directions:
        lines.append(f"weak direction of the Jacobian (σ/σ_max = {ratio:.1e}): "
                     + ", ".join(f"{k} {v:+.2f}" for k, v in load.items()))
    lines.append("torque parameters (Jm, Jl, kg, dg, bm, Qcm, Qcl) are relative to the prior Kq; "
                 "scale them by Kq_true/Kq_prior if the motor constant is known otherwise")
    if q:
        for k, w in q["whiteness"].items():
            lines.append(f"whiteness of the {k} innovations: {100 * w['fraction_outside']:.1f} % of "
                         f"lags 1..{w['lags']} outside the 95 % band ±{w['band']:.3f} (max |ρ| "
                         f"{w['max_abs_rho']:.3f}; Ljung–Box Q = {w['ljung_box_Q']:.1f}, p = "
                         f"{w['ljung_box_p']:.2g}) → {'white' if w['white'] else 'NOT white'}")
        n = q["nis"]
        lines.append(f"NIS mean {n['mean']:.3f} (χ² 95 % band [{n['band'][0]:.3f}, {n['band'][1]:.3f}] "
                     f"for {q['samples']} samples, 2 outputs) → "
                     f"{'consistent' if n['inside'] else 'outside the band'}")
    lines.append(f"fit: {result.samples} samples, criterion {result.cost:.6g}, s² = {result.s2:.3f}, "
                 f"{result.nfev} predictor runs, {result.seconds:.1f} s")
    return "\n".join(lines)


def estimator_yaml(base: dict, result, preset: str, alpha: float, sources) -> str:
    """The estimator YAML (config/ekf_nl.yaml's format) for the identified actuator."""
    d = dict(base)
    plant = dict(d.get("plant") or {})
    for p in result.params:
        if p.status == "identified":
            plant[p.name] = float(f"{p.value:.6g}")
    d["plant"] = plant
    sn, ss, sd = result.sigma
    d["R"] = [float(f"{sn * sn:.6g}"), float(f"{(ss / alpha) ** 2:.6g}")]
    d["input_noise_std"] = float(f"{sd:.6g}")
    d["preset"] = preset
    head = ["# Estimator for an identified actuator, written by 'fdi identify' (re-run it, do not edit).",
            f"# recordings: {', '.join(map(str, sources))}",
            f"# base preset: {base.get('preset')}; plant.* = identified values; R = diag(σ_n², (σ_s/α)²),",
            "# input_noise_std = σ_d (identified); Q1, Q2, P0, decay and load compensation: the base preset's."]
    for p in result.params + result.noise:
        if p.status == "identified":
            head.append(f"#   {p.name:<8} {p.value:.5g}  95 % [{p.lo:.5g}, {p.hi:.5g}]  ({MEANING.get(p.name, '')})")
        else:
            head.append(f"#   {p.name:<8} {p.value:.5g}  held at prior: {p.status} ({p.note.split(';')[0]})")
    return "\n".join(head) + "\n" + yaml.safe_dump({"/**/estimator": {"ros__parameters": d}},
                                                   sort_keys=False)


def plot_fit(prob, result, q: dict, outdir: str, seconds: float = 20.0) -> list:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    os.makedirs(outdir, exist_ok=True)
    qv = pr.packed(result.plant)
    files = []
    for si, (seg, (I, S, Z)) in enumerate(zip(prob.segs, q["runs"])):
        K = len(seg.u)
        sim = np.zeros((K, 2))
        pr.simulate_outputs(qv, prob.T, prob.substeps_for({p.name: p.value for p in result.params}),
                            seg.u, np.ascontiguousarray(Z[:, 6]), sim)
        t = np.arange(K) * prob.T
        m = t <= seconds
        fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
        ax[0].plot(t[m], seg.y[m, 0], lw=0.6, label="measured n_m")
        ax[0].plot(t[m], sim[m, 0], lw=0.8, label="simulated (identified model)")
        ax[0].set_ylabel("n_m [rad/s]")
        ax[0].legend(loc="upper right", fontsize=8)
        ax[1].plot(t[m], seg.y[m, 1], lw=0.6, label="measured s_m/α")
        ax[1].plot(t[m], sim[m, 1], lw=0.8, label="simulated")
        ax[1].set_ylabel("s0 [rad]")
        ax[1].legend(loc="upper right", fontsize=8)
        ax[2].plot(t[m], Z[m, 6], lw=0.8, color="k")
        ax[2].set_ylabel("reconstructed load Q_l [N·m]")
        ax[2].set_xlabel("time [s]")
        fig.suptitle(f"{os.path.basename(seg.name.rstrip('/'))}: measured vs simulated "
                     f"(free run from n_ref with the reconstructed load)")
        f = os.path.join(outdir, f"identify_fit_{si}.png")
        fig.tight_layout()
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f)
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    for a, (k, w) in zip(ax, q["whiteness"].items()):
        lags = np.arange(1, w["lags"] + 1)
        a.bar(lags, w["rho"], width=0.6)
        a.axhline(w["band"], color="r", ls="--", lw=0.8)
        a.axhline(-w["band"], color="r", ls="--", lw=0.8)
        a.set_title(f"{k} innovations: autocorrelation, 95 % band")
        a.set_xlabel("lag")
    fig.tight_layout()
    f = os.path.join(outdir, "identify_whiteness.png")
    fig.savefig(f, dpi=110)
    plt.close(fig)
    files.append(f)
    return files
