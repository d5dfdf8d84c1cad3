"""Prediction-error identification of the soft actuator model from fault-free recordings.

The criterion is the classical prediction-error one (Ljung, *System Identification*, ch. 7):
the one-step prediction errors r_k of the soft-model EKF (:mod:`.predictor`, with the unknown
load Q_l as a random walk) weighted by the inverse of their sample covariance Λ,
``V(θ) = Σ_k r_kᵀ Λ⁻¹ r_k``, minimised by ``scipy.optimize.least_squares`` (trust-region
reflective) over ``θ = log(p / p_prior)`` for the free physical parameters (bounded to a
factor 5 either side of the prior). The noise levels σ_n, σ_s, σ_d, which set the
predictor's gain, are then the maximum-likelihood values given θ (``scipy.optimize.minimize``
on ``½Σ(log det S_k + r_kᵀS_k⁻¹r_k)``), and a last warm-started physical fit uses the
gain and weighting they give (with ``outer > 1`` the two steps also alternate earlier). At the optimum the Jacobian J of the weighted errors gives the
covariance ``s²(JᵀJ)⁻¹`` of θ, hence 95 % intervals for p; a parameter whose interval is
wider than ``max_rel_ci`` or that loads on a near-singular direction of J (SVD, singular
value below ``svd_tol`` × the largest) is declared not identifiable by these data, held at
its prior, and the rest is refitted. The noise levels' intervals come from the outer
product of the per-sample likelihood scores. The Jacobian's columns are computed in
threads (the compiled predictor releases the GIL).
"""
from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares, minimize

from ..models.actuator import ActuatorParams
from . import predictor as pr
from .data import IdentificationError, Segment
from .parameters import FREE, NOISE, STRUCTURAL, check_free


@dataclass
class Options:
    free: tuple = FREE
    substeps: int = 10
    #: state noise intensity of the predictor's six states: small, so that the identified
    #: σ_n, σ_s, σ_d explain the innovations (with the monitor's Q1 = 100 on n_m the
    #: likelihood cannot tell σ_n and σ_d from it); model mismatch shows up in σ_d
    q1: tuple = (1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6)
    #: per-sample variance of the load random walk [(N·m)²]
    q_load: float = 1.0
    warmup: float = 0.3          # seconds of each recording not scored (filter start-up)
    max_rel_ci: float = 0.5      # 95 % half width above this fraction: not identifiable
    svd_tol: float = 1e-3        # singular value ratio below which a direction is singular
    bound_factor: float = 5.0
    max_nfev: int = 40
    final_nfev: int = 8          # the last fit, after the noise levels (warm start)
    outer: int = 1
    threads: int = 0             # 0: os.cpu_count()
    noise0: tuple = (0.3, 0.002, 1.0)
    #: spread of the prior of a parameter held at it (a factor at 95 %), for the consider term
    prior_factor: float = 3.0
    #: forward-difference step of the Jacobian in log parameters: 1 % (on recordings with
    #: stiction the criterion is rough below ~1e-4 relative: the predictor's gain at standstill
    #: is very sensitive; a 1 % step sees the trend, not the roughness)
    diff_step: float = 1e-2
    #: relative change of the criterion that ends the fit (the roughness's order)
    ftol: float = 1e-6


@dataclass
class ParamEstimate:
    name: str
    prior: float
    value: float
    lo: float = math.nan
    hi: float = math.nan
    status: str = "identified"   # identified | not identifiable | structural
    note: str = ""

    @property
    def rel_half_width(self) -> float:
        return 0.5 * (self.hi - self.lo) / self.value if self.value else math.inf


@dataclass
class Result:
    params: list
    noise: list
    plant: ActuatorParams
    sigma: tuple                 # (σ_n, σ_s, σ_d)
    singular_values: np.ndarray
    singular_directions: list    # [(ratio, {name: loading})] for near-singular directions
    cost: float
    s2: float
    samples: int
    inflation: float
    seconds: float
    nfev: int
    history: list = field(default_factory=list)
    options: Options | None = None

    def table(self):
        return self.params + self.noise


class Problem:
    """The predictor over a set of recordings for candidate parameters and noise levels."""

    def __init__(self, segs: list[Segment], prior: ActuatorParams, opts: Options):
        self.segs = segs
        self.prior = prior
        self.opts = opts
        self.T = segs[0].T
        if abs(prior.T - self.T) > 1e-12:
            self.prior = prior = prior.with_(T=self.T)
        self.k0 = max(1, int(round(opts.warmup / self.T)))
        if not pr.available():
            raise IdentificationError("identification needs numba (pip install numba, extra 'fast')")
        P0 = np.diag([1e-2, 1e-2, 1e-2, 1e-2, 1e-6, 1e-6, 1e2])
        self.P0 = P0
        self.q1 = np.asarray(opts.q1, float)
        self.bufs = [(np.zeros((len(s.u), 2)), np.zeros((len(s.u), 3)), np.zeros((len(s.u), 7)))
                     for s in segs]
        self.nfev = 0
        self.nsub = 0          # fixed sub-step count during a least-squares run (0: per call)
        self.samples = sum(len(s.u) - self.k0 for s in segs)

    def substeps_for(self, values: dict, margin: float = 1.0) -> int:
        """RK4 sub-steps keeping h·λ ≤ 2/margin for the stiffest mode: the load friction's
        slope at standstill ``Qcl·N/(v·Jl)`` (2000 s⁻¹ at the benchmark's values; RK4 is
        stable to h·λ ≈ 2.8 and chatters beyond, which makes the criterion rough)."""
        q = self.plant(values)
        lam = max(q.Qcl * q.N / (q.vsmooth * q.Jl),
                  (q.Qcm / q.vsmooth + q.bm + q.Kq * q.Kr) / q.Jm, 1.0 / q.tauf)
        return max(self.opts.substeps, int(math.ceil(self.T * lam * margin / 2.0)))

    def stable(self, values: dict, nsub: int) -> bool:
        return self.substeps_for(values, margin=2.0 / 2.6) <= nsub

    def plant(self, values: dict) -> ActuatorParams:
        return self.prior.with_(**{k: float(v) for k, v in values.items()})

    def run(self, values: dict, sigma, bufs=None, nsub: int | None = None):
        """[(INN, S3, ZP)] per segment, or None if the filter overflowed or the sub-step
        count ``nsub`` (default: :meth:`substeps_for`) is unstable for these values."""
        nsub = nsub or self.nsub or self.substeps_for(values)
        if not self.stable(values, nsub):
            return None
        q = pr.packed(self.plant(values))
        sn, ss, sd = sigma
        rs = (ss / self.prior.alpha) ** 2
        bufs = bufs or [(np.zeros((len(s.u), 2)), np.zeros((len(s.u), 3)), np.zeros((len(s.u), 7)))
                        for s in self.segs]
        self.nfev += 1
        for s, (I, S, Z) in zip(self.segs, bufs):
            n = pr.predict_errors(q, self.T, nsub, s.y, s.u, sn * sn, rs, sd * sd,
                                  self.q1, self.opts.q_load, self.P0, I, S, Z)
            if n < len(s.u):
                return None
        return bufs

    def innovations(self, out):
        return np.concatenate([I[self.k0:] for I, _, _ in out])

    def nll_terms(self, out):
        """Per-sample ½(log det S + NIS) and the NIS, scored samples only."""
        terms, nis = [], []
        for I, S, _ in out:
            I, S = I[self.k0:], S[self.k0:]
            det = S[:, 0] * S[:, 2] - S[:, 1] ** 2
            q = (S[:, 2] * I[:, 0] ** 2 - 2 * S[:, 1] * I[:, 0] * I[:, 1] + S[:, 0] * I[:, 1] ** 2) / det
            terms.append(0.5 * (np.log(det) + q))
            nis.append(q)
        return np.concatenate(terms), np.concatenate(nis)


def _threads(opts):
    import os
    return opts.threads or os.cpu_count() or 1


class _Fitter:
    """The three fits of :func:`identify` on one :class:`Problem`: the physical parameters
    (least squares on the weighted innovations, log-scaled, bounded), the noise levels
    (maximum likelihood) and the innovation weighting. They share the problem, the options,
    the thread pool of the finite-difference Jacobian and the log."""

    def __init__(self, prob, opts, pool, say):
        self.prob, self.opts, self.pool, self.say = prob, opts, pool, say

    def physical(self, names, values, sigma, Linv, max_nfev=None):
        """Least-squares fit of ``names`` (the others held at ``values``): (values, solution)."""
        prob, opts = self.prob, self.opts
        p0 = np.array([getattr(prob.prior, n) for n in names], float)
        x0 = np.log(np.array([values[n] for n in names]) / p0)
        lb = np.full(len(names), -math.log(opts.bound_factor))
        ub = -lb
        x0 = np.clip(x0, lb + 1e-9, ub - 1e-9)
        cache = {}
        # one sub-step count for the whole run (the criterion must not jump with it)
        prob.nsub = prob.substeps_for(values, margin=1.6)

        def resid_at(x, bufs=None):
            vals = dict(values)
            vals.update({n: float(v) for n, v in zip(names, p0 * np.exp(x))})
            out = prob.run(vals, sigma, bufs)
            if out is None:
                return None
            return (prob.innovations(out) @ Linv.T).ravel()

        def fun(x):
            key = x.tobytes()
            if key not in cache:
                r = resid_at(x)
                cache.clear()
                cache[key] = r if r is not None else np.full(2 * prob.samples, 1e3)
            return cache[key]

        def jac(x):
            f0 = fun(x)
            h = opts.diff_step

            def col(j):
                for step in ((h, -h) if x[j] + h <= ub[j] else (-h,)):
                    xj = x.copy()
                    xj[j] += step
                    r = resid_at(xj)
                    if r is not None:
                        return (r - f0) / step
                return np.zeros_like(f0)
            return np.column_stack(list(self.pool.map(col, range(len(x)))))

        sol = least_squares(fun, x0, jac=jac, bounds=(lb, ub), method="trf", x_scale=1.0,
                            ftol=opts.ftol, xtol=1e-4, gtol=1e-8,
                            max_nfev=max_nfev or opts.max_nfev)
        self.say(f"  least_squares: {sol.message} nfev {sol.nfev} njev {sol.njev} cost {sol.cost:.6g} "
                 f"x {np.round(sol.x, 3).tolist()}")
        vals = dict(values)
        vals.update({n: float(v) for n, v in zip(names, p0 * np.exp(sol.x))})
        prob.nsub = 0
        return vals, sol

    def noise(self, values, sigma):
        """Maximum-likelihood (σ_n, σ_s, σ_d) at the physical ``values``, from ``sigma``."""
        prob = self.prob

        def nll(ls):
            out = prob.run(values, tuple(np.exp(ls)))
            if out is None:
                return 1e30
            return float(prob.nll_terms(out)[0].sum())

        def grad(ls):
            f0 = nll(ls)
            h = 1e-3

            def g(i):
                e = ls.copy()
                e[i] += h
                return (nll(e) - f0) / h
            return f0, np.array(list(self.pool.map(g, range(len(ls)))))

        res = minimize(grad, np.log(sigma), jac=True, method="L-BFGS-B",
                       bounds=[(math.log(v) - 5, math.log(v) + 5) for v in sigma],
                       options={"ftol": 1e-7, "maxiter": 15})
        return tuple(float(v) for v in np.exp(res.x))

    def weighting(self, values, sigma):
        """L⁻¹ of the innovations' sample covariance Λ = L Lᵀ (the least-squares weighting)."""
        out = self.prob.run(values, sigma)
        if out is None:
            raise IdentificationError("the predictor diverges at the prior parameters; check "
                                      "the base estimator's plant values and the recordings' units")
        Lam = np.cov(self.prob.innovations(out).T)
        return np.linalg.inv(np.linalg.cholesky(Lam))


def _unidentifiable(sol, names, opts, say):
    """The parameters the optimum ``sol`` cannot pin down: {name: reason}, worst first, by
    the 95 % interval of the log-parameter (weights fixed as in the fit) and by the
    near-singular directions of the Jacobian."""
    J = sol.jac
    m, p = J.shape
    s2 = 2.0 * sol.cost / max(m - p, 1)
    U_, sv, Vt = np.linalg.svd(J, full_matrices=False)
    weak = sv < opts.svd_tol * sv[0]
    try:
        cov = s2 * np.linalg.inv(J.T @ J)
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        sd = np.full(p, np.inf)
    say(f"  singular values / largest: {np.array2string(sv / sv[0], precision=2)}; weakest "
        f"direction {dict(zip(names, np.round(Vt[-1], 2).tolist()))}; "
        f"sd(log) {np.round(sd, 3).tolist()}")
    half = np.expm1(1.96 * sd)               # relative upper half-width of the log interval
    flagged = {}
    for j, n in enumerate(names):
        if half[j] > opts.max_rel_ci:
            flagged[n] = f"95 % interval ±{100 * half[j]:.0f} % (> {100 * opts.max_rel_ci:.0f} %)"
    for i in np.flatnonzero(weak):
        j = int(np.argmax(np.abs(Vt[i])))
        flagged.setdefault(names[j], f"near-singular direction (σ ratio {sv[i] / sv[0]:.1e})")
    return {n: flagged[n] for n in sorted(flagged, key=lambda n: -half[names.index(n)])}


def identify(segs: list[Segment], prior: ActuatorParams | None = None,
             opts: Options | None = None, log=None) -> Result:
    """Identify the soft model's free parameters and the noise levels (module docstring)."""
    opts = opts or Options()
    free = list(check_free(opts.free))
    free = [n for n in free if n not in STRUCTURAL]
    prior = prior or ActuatorParams()
    prob = Problem(segs, prior, opts)
    say = log or (lambda m: None)
    t_start = time.perf_counter()
    pool = ThreadPoolExecutor(_threads(opts))
    fit = _Fitter(prob, opts, pool, say)
    values = {n: float(getattr(prob.prior, n)) for n in free}
    sigma = tuple(float(v) for v in opts.noise0)
    fixed_out: dict = {}
    history = []

    names = list(free)
    sol = None
    for rnd in range(4):                       # identifiability rounds
        for it in range(opts.outer):
            if it > 0:
                sigma = fit.noise(values, sigma)
            Linv = fit.weighting(values, sigma)
            values, sol = fit.physical(names, values, sigma, Linv)
            history.append({"round": rnd, "outer": it, "cost": float(sol.cost),
                            "nfev": int(sol.nfev), "runs": prob.nfev,
                            "seconds": round(time.perf_counter() - t_start, 2)})
            say(f"round {rnd + 1}.{it + 1}: cost {sol.cost:.6g}, {prob.nfev} predictor runs, "
                f"{time.perf_counter() - t_start:.1f} s")
        flagged = _unidentifiable(sol, names, opts, say)
        if not flagged:
            break
        # hold the flagged ones at their prior and refit the rest
        for n, why in flagged.items():
            fixed_out[n] = why
            values[n] = float(getattr(prob.prior, n))
            names.remove(n)
            say(f"not identifiable from these data: {n} ({why}); held at its prior")
        if not names:
            break
    # the noise levels: maximum likelihood given the physical parameters (they set the
    # predictor's gain); then a last, warm-started physical fit with that gain and weighting
    sigma = fit.noise(values, sigma)
    say(f"noise levels σ_n, σ_s, σ_d = {tuple(round(v, 6) for v in sigma)}, {prob.nfev} predictor "
        f"runs, {time.perf_counter() - t_start:.1f} s")
    if names:
        Linv = fit.weighting(values, sigma)
        values, sol = fit.physical(names, values, sigma, Linv, max_nfev=opts.final_nfev)
        say(f"final fit: cost {sol.cost:.6g}, {prob.nfev} predictor runs, "
            f"{time.perf_counter() - t_start:.1f} s")
    J = sol.jac if names else np.zeros((1, 0))
    p = J.shape[1]
    held = list(fixed_out)
    Jb = _columns(prob, held + list(STRUCTURAL), values, sigma, Linv, pool)
    cov, s2, infl = _covariance(sol, J, Jb[:, :len(held)], opts.prior_factor)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    sv = np.linalg.svd(J, compute_uv=False) if p else np.zeros(0)
    # diagnostic: the structural symmetries, measured (SVD with the held names' columns)
    directions = _directions(names + held + list(STRUCTURAL), np.column_stack([J, Jb]) if p else Jb,
                             opts.svd_tol)
    params = _estimates(prob.prior, free, names, values, sd, fixed_out)
    noise = _noise_intervals(prob, values, sigma)
    pool.shutdown()
    return Result(params=params, noise=noise, plant=prob.plant(values), sigma=sigma,
                  singular_values=sv, singular_directions=directions, cost=float(sol.cost),
                  s2=float(s2), samples=prob.samples, inflation=float(infl), seconds=time.perf_counter() - t_start,
                  nfev=prob.nfev, history=history, options=opts)


def _covariance(sol, J, Jb, prior_factor: float):
    """(cov, s², inflation) of the identified log-parameters at the optimum ``sol``.

    cov = s²·infl·(JᵀJ)⁻¹: coloured errors carry less information than their count, so it is
    inflated by n/n_eff of the weighted errors (1 for white ones; Geyer's initial positive
    sequence, diagnostics.py). Plus the "consider" term of the parameters held at their prior
    (Schmidt consider analysis, columns ``Jb``): a held parameter wrong by δ_b moves the
    estimates by G·δ_b, G = (JᵀJ)⁻¹JᵀJ_b; with δ_b ~ N(0, σ_b²) (σ_b: the prior's spread, a
    factor ``prior_factor`` at 95 %) the intervals widen by G Σ_b Gᵀ."""
    from .diagnostics import effective_samples

    m, p = J.shape
    s2 = 2.0 * sol.cost / max(m - p, 1)
    e = sol.fun.reshape(-1, 2)
    infl = max(1.0, max(len(e) / max(effective_samples(e[:, i]), 1.0) for i in range(2)))
    cov = s2 * infl * np.linalg.pinv(J.T @ J) if p else np.zeros((0, 0))
    if Jb.shape[1] and p:
        G = np.linalg.pinv(J.T @ J) @ J.T @ Jb
        sb = math.log(prior_factor) / 1.96
        cov = cov + (sb * sb) * (G @ G.T)
    return cov, s2, infl


def _estimates(prior, free, names, values, sd, fixed_out) -> list:
    """One ParamEstimate per free and structural parameter: identified ones with their 95 %
    interval (log scale, σ ``sd``), the others at their prior with the reason."""
    params = []
    for n in free + [s for s in STRUCTURAL if s not in free]:
        pv = float(getattr(prior, n))
        if n in names:
            j = names.index(n)
            v = values[n]
            params.append(ParamEstimate(n, pv, v, v * math.exp(-1.96 * sd[j]), v * math.exp(1.96 * sd[j])))
        elif n in fixed_out:
            params.append(ParamEstimate(n, pv, pv, status="not identifiable", note=fixed_out[n]))
        else:
            params.append(ParamEstimate(n, pv, pv, status="structural", note=STRUCTURAL[n]))
    return params


def _columns(prob, names, values, sigma, Linv, pool):
    """Forward-difference Jacobian columns (log parameters) of the weighted errors."""
    base = prob.run(values, sigma)
    f0 = (prob.innovations(base) @ Linv.T).ravel()

    def col(n):
        v = dict(values)
        h = prob.opts.diff_step
        v[n] = float(v.get(n, getattr(prob.prior, n))) * math.exp(h)
        out = prob.run(v, sigma)
        return np.zeros_like(f0) if out is None else ((prob.innovations(out) @ Linv.T).ravel() - f0) / h
    cols = list(pool.map(col, names))
    return np.column_stack(cols) if cols else np.zeros((len(f0), 0))


def _directions(names, J, tol):
    """The weakest directions of J: those with a singular value below ``tol`` × the largest,
    and at least the two weakest, with their ratio and the parameters loading on them
    (|loading| ≥ 0.1)."""
    if J.shape[1] == 0:
        return []
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    out = []
    for i in range(len(sv)):
        ratio = sv[i] / sv[0]
        if ratio < tol or i >= len(sv) - 2:
            load = {names[j]: round(float(Vt[i, j]), 3) for j in range(len(names))
                    if abs(Vt[i, j]) >= 0.1}
            out.append((float(ratio), load))
    return out


def _noise_intervals(prob, values, sigma):
    """σ estimates with 95 % intervals from the outer product of per-sample scores (BHHH)."""
    base = prob.run(values, sigma)
    t0 = prob.nll_terms(base)[0]
    h = 1e-4
    G = []
    for i in range(3):
        s = list(sigma)
        s[i] *= math.exp(h)
        G.append((prob.nll_terms(prob.run(values, tuple(s)))[0] - t0) / h)
    G = np.array(G)
    info = G @ G.T
    try:
        sd = np.sqrt(np.maximum(np.diag(np.linalg.inv(info)), 0.0))
    except np.linalg.LinAlgError:
        sd = np.full(3, np.inf)
    out = []
    for i, n in enumerate(NOISE):
        v = sigma[i]
        out.append(ParamEstimate(n, float(prob.opts.noise0[i]), v, v * math.exp(-1.96 * sd[i]),
                                 v * math.exp(1.96 * sd[i])))
    return out
