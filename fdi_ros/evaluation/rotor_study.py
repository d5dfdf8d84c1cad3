"""The rotor study: EKF correction of the modelled rotor, the augmented EKF and the UKF.

Reproduces the thesis experiment on the ROTOR.md rotor and goes beyond it. The "measured"
data are the true rotor's noise-free displacements at Δt = 1e-4 s over 1 s; the filters
carry the *modelled* rotor (20 % of the unbalance, 1e-6 initial displacements). Two
covariance designs: ``thesis`` (Q = 0.1·I per step, P0 = 1e-4·I, R = 1e-3·I) and
``eq23`` — Q from the white-noise acceleration model of the thesis's eq. 23 with physically
scaled states (acceleration PSD ``s_a`` on the translations, ``s_a/ℓ²`` on the rotations,
ℓ = 0.1 m, ``s_a = 2·a₀²/(πΩ)`` with ``a₀ = m·e·Ω²/m_disk``: the velocity a force of the
nominal unbalance's size builds in a quarter revolution), R from eq. 24 (σ_z = 1 µm
displacement probes; no velocity sensors, so the σ_v block is absent) and P0 from the
expected initial error (10 µm, 1 mm/s; rotations /ℓ). Reported: the RMS displacement error
at the bearing nodes 2, 10 and the disks 4, 8 for the uncorrected model and for the EKF
with 2, 4, 6 and 10 measured DOFs (none at those nodes); the augmented EKF estimating
θ = [m·e·cos φ, m·e·sin φ] from the 20 % start (time to |θ| within 5 % and phase within 5°
for the rest of the run, final σ); the UKF on the same problems with its wall time.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from ..estimation.config import EKFConfig
from ..estimation.ekf import ParameterEKF
from ..estimation.ukf import UnscentedEstimator
from ..models.rotor import MEASURED_SETS, RotorParams, build_from_dict
from ..sim.rotor_sim import RotorScenario, simulate

EVAL_NODES = ("n2", "n10", "n4", "n8")
ELL = 0.1   # length scale of the rotations [m]


def eq23_psd(params: RotorParams | None = None) -> float:
    """Acceleration PSD ``s_a = 2 a₀²/(πΩ)`` [m²/s³] with ``a₀ = m·e·Ω²/m_disk``."""
    q = params or RotorParams()
    a0 = q.me * q.Omega ** 2 / q.disk_m
    return 2.0 * a0 * a0 / (np.pi * q.Omega)


def eq23_Qd(dof_names, s_a: float, dt: float, ell: float = ELL) -> np.ndarray:
    """Thesis eq. 23: ``Qd = [[s Δt³/3 I, s Δt²/2 I], [s Δt²/2 I, s Δt I]]`` per DOF
    (s = s_a on translations, s_a/ℓ² on rotations), states ordered [q; q̇]."""
    s = np.array([s_a / ell ** 2 if n.endswith(("_ty", "_tz")) else s_a for n in dof_names])
    B = np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
    return np.kron(B, np.diag(s))


def filter_config(design: str, measured, *, dt: float = 1e-4, reduction: str | None = None,
                  augmented: bool = False, s_a: float | None = None, sigma_z: float = 1e-6,
                  q2_rel: float = 1e-3, x0_disp: float = 1e-6, unbalance_fraction: float = 0.2,
                  plant_extra: dict | None = None) -> EKFConfig:
    """EKFConfig of one study filter (design ``thesis`` or ``eq23``).

    Non-augmented: the model applies ``unbalance_fraction·θ`` as a known unbalance.
    Augmented: θ is estimated, starting at ``unbalance_fraction·θ``, pseudo-noise
    ``(q2_rel·m·e)²`` per sample, σ_θ0 = 2e-4 kg·m (eq23) or 1e-2 (thesis: 1e-4·I).
    """
    q = RotorParams.from_dict(plant_extra or {})
    plant = dict(plant_extra or {}, measured=list(measured), reduction=reduction or "none")
    if not augmented:
        plant["unbalance_fraction"] = unbalance_fraction
    m = build_from_dict(plant)
    nd = m.ndof
    x0 = np.concatenate([np.full(nd, x0_disp), np.zeros(nd)])
    d = dict(model="rotor", plant=plant, x0=x0.tolist(), sample_time=dt,
             estimate=["theta_c", "theta_s"] if augmented else [])
    nt = 2 if augmented else 0
    if design == "thesis":
        d.update(Q1=0.1 / dt, R=1e-3, P0=1e-4, Q2=[(q2_rel * q.me) ** 2] * nt)
    elif design == "eq23":
        s = eq23_psd(q) if s_a is None else s_a
        isrot = np.array([n.endswith(("_ty", "_tz")) for n in m.dof_names])
        sq = np.where(isrot, 1e-5 / ELL, 1e-5)
        sv = np.where(isrot, 1e-3 / ELL, 1e-3)
        P0 = np.concatenate([sq ** 2, sv ** 2, [2e-4 ** 2] * nt])
        d.update(Q1=eq23_Qd(m.dof_names, s, dt) / dt, q_discretization="euler",
                 R=sigma_z ** 2, P0=P0.tolist(), Q2=[(q2_rel * q.me) ** 2] * nt)
    else:
        raise ValueError(f"unknown design {design!r}; use 'thesis' or 'eq23'")
    if augmented:
        d["theta0"] = (unbalance_fraction * q.theta).tolist()
    return EKFConfig.from_dict(d)


def run_filter(cfg: EKFConfig, sim, kind: str = "ekf"):
    """Run EKF or UKF over a simulation; returns dict of arrays and the wall time."""
    f = (UnscentedEstimator if kind == "ukf" else ParameterEKF)(cfg)
    Y = sim.measure(f.model.output_names)
    K = len(sim.t)
    Z = np.empty((K, f.n)); SIG = np.empty((K, f.n)); NIS = np.empty(K)
    t0 = time.perf_counter()
    for k in range(K):
        r = f.step(float(sim.t[k]), Y[k], sim.u[k])
        Z[k] = r.z; SIG[k] = r.sigma; NIS[k] = r.nis
    wall = time.perf_counter() - t0
    return dict(z=Z, sigma=SIG, nis=NIS, wall=wall, model=f.model, nx=f.nx)


def node_rms(x_est, est_names, sim, nodes=EVAL_NODES, t0: float = 0.0):
    """RMS over time and both directions of the displacement error at each node [µm]."""
    sel = sim.t >= t0 - 1e-12
    out = {}
    for nd in nodes:
        nm = [f"{nd}_y", f"{nd}_z"]
        e = x_est[sel][:, [est_names.index(n) for n in nm]] - sim.disp(nm)[sel]
        out[nd] = float(1e6 * np.sqrt(np.mean(e ** 2)))
    return out


def convergence(theta_hat, theta_true, t, tol_mag=0.05, tol_deg=5.0):
    """First time after which |θ̂| is within tol_mag of |θ| and the phase within tol_deg
    for the rest of the run (None if never)."""
    mag = np.hypot(theta_hat[:, 0], theta_hat[:, 1]) / np.hypot(theta_true[:, 0], theta_true[:, 1]) - 1.0
    dph = np.degrees(np.angle((theta_hat[:, 0] + 1j * theta_hat[:, 1]) /
                              (theta_true[:, 0] + 1j * theta_true[:, 1])))
    ok = (np.abs(mag) <= tol_mag) & (np.abs(dph) <= tol_deg)
    if ok.all():
        return float(t[0])
    last_bad = np.where(~ok)[0][-1]
    return None if last_bad + 1 >= len(t) else float(t[last_bad + 1])


def run_study(reduction: str | None = None, sets=(2, 4, 6, 10), ukf: bool = True, verbose=False):
    """The whole study; returns a JSON-serialisable dict of measured results."""
    log = (lambda *a: print(*a, file=sys.stderr)) if verbose else (lambda *a: None)
    q = RotorParams()
    meas = simulate("measured")
    bad = simulate("modelled")
    dof = bad.dof_names
    res = dict(setup=dict(dt=1e-4, duration=1.0, rpm=q.rpm, reduction=reduction or "none",
                          eq23_s_a=eq23_psd(q), sigma_z=1e-6, ell=ELL,
                          measured_sets={str(k): list(v) for k, v in MEASURED_SETS.items()}),
               truth_rms={nd: float(1e6 * np.sqrt(np.mean(meas.disp([f"{nd}_y", f"{nd}_z"]) ** 2)))
                          for nd in EVAL_NODES})
    rows = [dict(filter="none (modelled model)", design="-", n_meas=0,
                 rms=node_rms(bad.x, dof, meas), rms_late=node_rms(bad.x, dof, meas, t0=0.5),
                 wall_s=None)]
    log("uncorrected", rows[0]["rms"])
    runs = [("ekf", d, n) for d in ("thesis", "eq23") for n in sets]
    if ukf:
        runs.append(("ukf", "eq23", 4))
    for kind, design, n in runs:
        cfg = filter_config(design, MEASURED_SETS[n], reduction=reduction)
        out = run_filter(cfg, meas, kind)
        names = out["model"].state_names
        row = dict(filter=kind.upper(), design=design, n_meas=n,
                   rms=node_rms(out["z"][:, :out["nx"]], names, meas),
                   rms_late=node_rms(out["z"][:, :out["nx"]], names, meas, t0=0.5),
                   wall_s=out["wall"], samples_per_s=len(meas.t) / out["wall"],
                   nis_mean=float(np.mean(out["nis"][1:])))
        rows.append(row)
        log(kind, design, n, row["rms"], f"{row['samples_per_s']:.0f}/s")
    res["correction"] = rows

    # ---- augmented filters: θ from the 20 % start
    aug = []
    noisy = simulate(RotorScenario("measured_noisy", noise_std=1e-6, seed=1))
    cases = [("ekf", "eq23", 4, meas, None), ("ekf", "eq23", 2, meas, None),
             ("ekf", "eq23", 4, meas, 1e-4), ("ekf", "eq23", 4, noisy, 1e-4),
             ("ekf", "thesis", 4, meas, None)]
    if ukf:
        cases += [("ukf", "eq23", 4, meas, 1e-4), ("ukf", "eq23", 4, noisy, 1e-4)]
    for kind, design, n, sim, s_a in cases:
        cfg = filter_config(design, MEASURED_SETS[n], reduction=reduction, augmented=True, s_a=s_a)
        out = run_filter(cfg, sim, kind)
        th = out["z"][:, -2:]
        sg = out["sigma"][:, -2:]
        fin = th[-1]
        tc = convergence(th, sim.theta, sim.t)
        row = dict(filter=kind.upper(), design=design, n_meas=n,
                   s_a=(eq23_psd(q) if s_a is None else s_a) if design == "eq23" else None,
                   noise_um=sim.scenario.noise_std * 1e6,
                   t_conv_s=tc, theta_final_rel=(fin / q.me).tolist(),
                   mag_err_pct=float(100 * (np.hypot(*fin) / q.me - 1)),
                   phase_err_deg=float(np.degrees(np.arctan2(fin[1], fin[0]))),
                   sigma_final_rel=(sg[-1] / q.me).tolist(),
                   rms=node_rms(out["z"][:, :out["nx"]], out["model"].state_names, sim),
                   wall_s=out["wall"], samples_per_s=len(sim.t) / out["wall"])
        aug.append(row)
        log("aug", kind, design, n, s_a, sim.scenario.name, tc, row["mag_err_pct"], row["sigma_final_rel"])
    res["augmented"] = aug

    # ---- bearing-error variant (thesis variant 4): the filter's model has k_z, c_z −30 %
    bv = simulate("bearing_error")
    q4 = {"k_z": [7e7, 7e7], "c_z": [350.0, 350.0]}
    brow = [dict(filter="none (bearing-error model)", n_meas=0, rms=node_rms(bv.x, dof, meas),
                 rms_late=node_rms(bv.x, dof, meas, t0=0.5))]
    for aug_ in (False, True):
        cfg = filter_config("eq23", MEASURED_SETS[4], reduction=reduction, augmented=aug_,
                            s_a=1e-4 if aug_ else None, unbalance_fraction=1.0 if not aug_ else 0.2,
                            plant_extra=q4)
        out = run_filter(cfg, meas, "ekf")
        names = out["model"].state_names
        row = dict(filter="EKF eq23" + (" augmented" if aug_ else ""), n_meas=4,
                   rms=node_rms(out["z"][:, :out["nx"]], names, meas),
                   rms_late=node_rms(out["z"][:, :out["nx"]], names, meas, t0=0.5),
                   samples_per_s=len(meas.t) / out["wall"])
        if aug_:
            fin = out["z"][-1, -2:]
            row.update(theta_final_rel=(fin / q.me).tolist(),
                       mag_err_pct=float(100 * (np.hypot(*fin) / q.me - 1)),
                       phase_err_deg=float(np.degrees(np.arctan2(fin[1], fin[0]))),
                       t_conv_s=convergence(out["z"][:, -2:], meas.theta, meas.t))
        brow.append(row)
        log("bearing variant", row)
    res["bearing_error"] = brow
    return res


def _f(v, fmt="{:.4g}"):
    return "-" if v is None else fmt.format(v)


def format_tables(res: dict) -> str:
    L = []
    s = res["setup"]
    L.append(f"Rotor study: Δt = {s['dt']} s, {s['duration']} s, {s['rpm']:.0f} rpm, estimator model "
             f"reduction = {s['reduction']}; eq23 s_a = {s['eq23_s_a']:.3g} m²/s³, σ_z = {s['sigma_z']:g} m")
    L.append("truth RMS [µm]: " + ", ".join(f"{k} {v:.4g}" for k, v in res["truth_rms"].items()))
    L.append("")
    L.append("RMS displacement error [µm] over 0–1 s (in brackets: over 0.5–1 s)")
    hdr = f"{'filter':<22}{'design':<8}{'DOFs':>5}" + "".join(f"{n:>20}" for n in EVAL_NODES) + f"{'wall s':>8}{'samples/s':>11}"
    L.append(hdr)
    for r in res["correction"]:
        cells = "".join(f"{_f(r['rms'][n]):>10} ({_f(r['rms_late'][n])})".rjust(20) for n in EVAL_NODES)
        L.append(f"{r['filter']:<22}{r['design']:<8}{r['n_meas']:>5}{cells}{_f(r['wall_s'], '{:.2f}'):>8}"
                 f"{_f(r.get('samples_per_s'), '{:.0f}'):>11}")
    L.append("")
    L.append("Augmented filters: θ from 20 %; t_conv = time after which | |θ̂|/|θ|−1 | ≤ 5 % and |Δφ| ≤ 5° hold")
    L.append(f"{'filter':<6}{'design':<8}{'DOFs':>5}{'s_a':>10}{'noise µm':>9}{'t_conv s':>10}{'|θ| err %':>10}"
             f"{'φ err °':>9}{'σ/me (c,s)':>20}{'wall s':>8}{'samples/s':>11}")
    for r in res["augmented"]:
        sg = "{:.3g}, {:.3g}".format(*r["sigma_final_rel"])
        L.append(f"{r['filter']:<6}{r['design']:<8}{r['n_meas']:>5}{_f(r['s_a'], '{:.3g}'):>10}{r['noise_um']:>9g}"
                 f"{_f(r['t_conv_s'], '{:.4f}'):>10}{r['mag_err_pct']:>10.3f}{r['phase_err_deg']:>9.3f}{sg:>20}"
                 f"{r['wall_s']:>8.2f}{r['samples_per_s']:>11.0f}")
    if res.get("bearing_error"):
        L.append("")
        L.append("Bearing-error variant (filter model k_z, c_z −30 %, true unbalance or θ estimated from 20 %), 4 DOFs")
        for r in res["bearing_error"]:
            cells = "".join(f"{_f(r['rms'][n]):>10} ({_f(r['rms_late'][n])})".rjust(20) for n in EVAL_NODES)
            extra = ""
            if "mag_err_pct" in r:
                extra = (f"  |θ| err {r['mag_err_pct']:.2f} %, φ err {r['phase_err_deg']:.2f}°, "
                         f"t_conv {_f(r['t_conv_s'], '{:.4f}')} s")
            L.append(f"{r['filter']:<30}{cells}{extra}")
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="fdi rotor study", description=__doc__.split("\n")[0])
    ap.add_argument("--json", metavar="FILE", help="also write the results as JSON to FILE ('-' = stdout only)")
    ap.add_argument("--reduction", choices=["none", "guyan"], default="none",
                    help="estimator model: full 88 states or Guyan-reduced 44 (truth is always full)")
    ap.add_argument("--no-ukf", action="store_true", help="skip the UKF runs")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    res = run_study(None if a.reduction == "none" else a.reduction, ukf=not a.no_ukf, verbose=not a.quiet)
    if a.json == "-":
        print(json.dumps(res, indent=1))
        return 0
    print(format_tables(res))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
