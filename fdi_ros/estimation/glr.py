"""Willsky–Jones generalised likelihood ratio (GLR) on the EKF-NL's innovations (issue 15).

In steady state only the sum of the current fault f_a and the load Q_l (current-equivalent,
N·Kq = 15 N·m/A) is observable; the only separate signature is the gear's transient in the
first samples after a step. The EKF splits every step between f̂_a and i2 by their prior
variances and does not use that transient. This module runs beside the filter and tests,
at every sample, the hypotheses "a step of unknown size ν of type j began at θ" for the
jump types j ∈ {f_a, Q_l} (and optionally f_s) and every onset θ in a window of W samples,
each on a grid of sub-sample onsets (a step between two samples gives a partial first
sample). For each hypothesis the innovation signature G_k(θ, j) — the change of the
innovation ν_k that the step would cause through the filter — is propagated recursively
with the filter's own gain K_k (Willsky & Jones 1976):

    α_{k} = Φ̃ α_{k−1} + b_j          (the true states' response to the step, from θ on)
    β_{k|k−1} = Φ̃ β_{k−1|k−1}         (the filter's predicted response)
    G_k = H (α_k − β_{k|k−1})          (the innovation's response)
    β_{k|k} = β_{k|k−1} + K_k G_k

with Φ̃ and b_j the zero-order-hold discretisation, at the filter's estimate, of the soft
model's Jacobian with the Coulomb friction slopes removed (a step of tens of N·m saturates
the friction at once; the tanh slope at standstill, 200 N·m·s/rad on the load side, is a
small-signal property that would make every load step look damped). The step enters α in
the interval where the plant's step is, not one sample later as the filter's own
random-walk parameter model would have it. Then d = Σ Gᵀ S⁻¹ ν, C = Σ Gᵀ S⁻¹ G, the size
estimate ν̂ = d/C and the log-likelihood ratio ℓ = d²/C (twice the log of the GLR).
The evidence per type j is the largest ℓ over θ and the sub-sample grid, with its ν̂ and θ̂;
isolation is the log-likelihood ratio ℓ_fa − ℓ_Ql. Sizes of f_a are in A, of Q_l in
current-equivalent A (a Q_l step of −15·ν N·m), so that ν̂ has the same sign and steady-state
meaning for both.

ROS-free; the filter quantities (Φ, K, S, ν, H) are read from the :class:`ParameterEKF` after
each step (:class:`FilterTap`).
"""
from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from .ekf import ParameterEKF

#: the jump types a GLR can test (a Q_l step of size ν means Q_l = −load_per_amp·ν N·m)
JUMPS = ("f_a", "Q_l", "f_s")


class FilterTap:
    """Φ_k (the prediction's transition matrix from sample k−1 to k), K_k, S_k and ν_k of a
    :class:`ParameterEKF` after its step k. With the compiled actuator backend they are read
    from its workspace (no recomputation); otherwise Φ is recomputed by the NumPy backend at
    the previous posterior and K from P⁻ (the same arithmetic)."""

    def __init__(self, ekf: ParameterEKF):
        self.ekf = ekf
        b = ekf.backend
        n, ny = ekf.n, ekf.model.ny
        self.n, self.ny = n, ny
        self._numba = getattr(b, "name", "") == "numba" and getattr(b, "kind", "") == "soft"
        if self._numba:
            # the packed constants' header: the offset of the update's workspace in W, where
            # joseph_update leaves P Hᵀ then K; the prediction leaves Φ at W[:n²]
            self._wo = int(b.C[9])
        self._prev = None

    def before(self) -> None:
        """Remember the posterior and command before a step (the NumPy path needs them)."""
        e = self.ekf
        if not self._numba:
            self._prev = (e.z.copy(), e.P.copy(), None if e.u is None else e.u.copy(), e.t, e.ell)

    def after(self, res):
        """(Φ or None on the first sample, K (n, ny), S (ny, ny), ν (ny))."""
        e = self.ekf
        n, ny = self.n, self.ny
        S = np.asarray(res.S, float).reshape(ny, ny)
        r = np.asarray(res.innovation, float)
        if self._numba:
            W = e.backend.W
            Phi = W[:n * n].reshape(n, n).copy()
            o = self._wo + n * ny
            K = W[o:o + n * ny].reshape(n, ny).copy()
            return Phi, K, S, r
        z0, P0, u0, t0, ell0 = self._prev
        if u0 is None or t0 is None:
            Phi = None
            Pm = P0
        else:
            Phi, Qd = e._numpy.discretization(z0, u0, float(res.t) - t0, ell0)
            Pm = Phi @ P0 @ Phi.T + Qd
        spec = e.spec
        Cx, Cp = spec.model.h_jacobians(z0[:spec.nx], spec.p_full(z0[spec.nx:], ell0))
        H = np.hstack([Cx, Cp[:, spec.theta_idx]])
        K = np.linalg.solve(S, (Pm @ H.T).T).T
        return Phi, K, S, r


@dataclass
class GLRConfig:
    """Settings of :class:`InnovationGLR`.

    window: onsets tested, in samples back from the current one (W).
    subsample: onsets per sample interval (1: the step at the start of the interval only).
    jumps: jump types tested (subset of ``JUMPS``).
    friction: keep the tanh Coulomb slopes in the signature model (False: removed).
    load_per_amp: N·m of Q_l per current-equivalent ampere (N·Kq)."""

    window: int = 10
    subsample: int = 4
    jumps: tuple = ("f_a", "Q_l")
    friction: bool = False
    load_per_amp: float = 15.0

    def __post_init__(self):
        if int(self.window) < 1:
            raise ValueError(f"glr.window: {self.window!r} must be ≥ 1 sample")
        if int(self.subsample) < 1:
            raise ValueError(f"glr.subsample: {self.subsample!r} must be ≥ 1")
        bad = [j for j in self.jumps if j not in JUMPS]
        if bad or not self.jumps:
            raise ValueError(f"glr.jumps: {list(self.jumps)!r} must be a non-empty subset of {list(JUMPS)}")
        if not self.load_per_amp > 0:
            raise ValueError(f"glr.load_per_amp: {self.load_per_amp!r} must be > 0 N·m/A")
        self.window, self.subsample, self.jumps = int(self.window), int(self.subsample), tuple(self.jumps)


@dataclass
class GLREvidence:
    """Per jump type j (in ``jumps`` order): the largest ℓ_j over the window, its size ν̂_j
    (A or current-equivalent A; rad for f_s) and its onset age (samples back: 0 = the step
    lies in the last interval) with the sub-sample fraction; ``ell_max`` the largest of all."""

    jumps: tuple
    ell: np.ndarray
    nu: np.ndarray
    age: np.ndarray
    frac: np.ndarray

    def of(self, j: str):
        i = self.jumps.index(j)
        return float(self.ell[i]), float(self.nu[i]), int(self.age[i])


class InnovationGLR:
    """The Willsky–Jones GLR beside one :class:`ParameterEKF` on the soft actuator model (see
    the module doc). Call :meth:`step` instead of ``ekf.step``; it returns the filter's
    :class:`StepResult` and the :class:`GLREvidence`. :meth:`restart` drops every open
    hypothesis (after a decision, so that one step is not found twice)."""

    def __init__(self, ekf: ParameterEKF, config: GLRConfig | None = None):
        self.ekf = ekf
        self.cfg = cfg = config or GLRConfig()
        m = ekf.model
        if tuple(m.state_names) != ("n_f", "i2", "n_m", "n_l", "s0", "s_l"):
            raise ValueError("glr: the innovation GLR needs the soft actuator model (6 states)")
        self.tap = FilterTap(ekf)
        sig = copy.copy(m)
        if not cfg.friction:
            sig.params = dataclasses.replace(m.params, Qcm=0.0, Qcl=0.0)
        self._sig = sig
        self.nx, self.n = ekf.nx, ekf.n
        spec = ekf.spec
        Cx, Cp = m.h_jacobians(np.zeros(m.nx), np.zeros(m.np_))
        self.H = np.hstack([Cx, Cp[:, spec.theta_idx]])
        self.alpha_s = float(m.params.alpha)
        self.J = len(cfg.jumps)
        self.Wn = cfg.window
        self.q = cfg.subsample
        self.M = self.J * self.Wn * self.q           # columns: (age, j, frac) flattened
        self.reset()

    def reset(self) -> None:
        n, M = self.n, self.M
        self.Al = np.zeros((n, M))        # α_k per hypothesis
        self.Be = np.zeros((n, M))        # β_{k|k} per hypothesis
        self.d = np.zeros(M)
        self.C = np.zeros(M)
        self.live = np.zeros(M, bool)
        self.k = 0

    restart = reset

    # ------------------------------------------------------------ signature model
    def _signature_system(self, z, ell, dt):
        """(Φ̃ over dt, B_q (n, J·q): the response at the sample of a unit step of each type
        that began at fraction φ = i/q of the interval). Zero-order hold of
        [[A, B_θ, B_in], [0, Fθ, 0], [0, 0, 0]] at the estimate z."""
        e = self.ekf
        spec = e.spec
        nx, n, cfg = self.nx, self.n, self.cfg
        m = self._sig
        x, th = z[:nx], z[nx:]
        p = spec.p_full(th, ell)
        A, Bp, _ = m.jacobians(x, np.zeros(1), p)
        cols = []
        for j in cfg.jumps:
            if j == "f_a":
                cols.append(Bp[:, 0])
            elif j == "Q_l":
                cols.append(-cfg.load_per_amp * Bp[:, 2])   # current-equivalent: Q_l = −15·ν
            else:
                cols.append(np.zeros(nx))                    # f_s enters y directly
        J = len(cols)
        N = n + J
        G = np.zeros((N, N))
        G[:nx, :nx] = A
        G[:nx, nx:n] = Bp[:, spec.theta_idx]
        G[nx:n, nx:n] = np.diag(spec.Ftheta)
        G[:nx, n:] = np.stack(cols, axis=1)
        q = self.q
        Eh = expm(G * (dt / q))
        Ph, Gh = Eh[:n, :n], Eh[:n, n:]
        # response at the sample of a step that began (q − i)·h before it: Σ_{r<q−i} Φ_h^r Γ_h
        B = np.zeros((n, J, q))
        acc = np.zeros((n, J))
        pw = np.eye(n)
        resp = []
        for r in range(q):
            acc = acc + pw @ Gh
            resp.append(acc.copy())
            pw = pw @ Ph
        Phi = pw
        for i in range(q):
            B[:, :, i] = resp[q - 1 - i]          # fraction i/q: (q − i) sub-intervals of effect
        for jj, j in enumerate(cfg.jumps):
            if j == "f_s":                         # a sensor step: a measurement offset, no state
                B[:, jj, :] = 0.0
        return Phi, B, np.stack(cols, axis=1)

    # ------------------------------------------------------------ per sample
    def step(self, t: float, y, u):
        """One filter step and the GLR update: (StepResult, GLREvidence)."""
        e = self.ekf
        z_prev = e.z.copy()
        ell_prev = e.ell
        t_prev = e.t
        self.tap.before()
        res = e.step(t, y, u)
        _, K, S, r = self.tap.after(res)
        ev = self.update(res, K, S, r, z_prev, ell_prev, None if t_prev is None else float(t) - t_prev)
        return res, ev

    def update(self, res, K, S, r, z_prev, ell_prev, dt):
        """The GLR update after the filter's step: the window shifted by one sample, α, β,
        G, d and C of every hypothesis advanced with the signature system at the previous
        posterior ``z_prev`` (and ℓ ``ell_prev``) over ``dt`` and the filter's K, S, ν."""
        cfg = self.cfg
        J, Wn, q, n = self.J, self.Wn, self.q, self.n
        H = self.H
        if dt is None:                                  # first sample: nothing to test
            return self._evidence()
        Phi, B, _ = self._signature_system(z_prev, ell_prev, dt)
        # shift the window: drop the oldest age, open the new age-0 hypotheses
        Al = self.Al.reshape(n, Wn, J, q)
        Be = self.Be.reshape(n, Wn, J, q)
        d = self.d.reshape(Wn, J, q)
        C = self.C.reshape(Wn, J, q)
        live = self.live.reshape(Wn, J, q)
        Al[:, 1:] = Al[:, :-1].copy()
        Be[:, 1:] = Be[:, :-1].copy()
        d[1:] = d[:-1].copy()
        C[1:] = C[:-1].copy()
        live[1:] = live[:-1].copy()
        Al[:, 0] = 0.0
        Be[:, 0] = 0.0
        d[0] = 0.0
        C[0] = 0.0
        live[0] = True
        self.Al = Al = Al.reshape(n, -1)
        self.Be = Be = Be.reshape(n, -1)
        self.d, self.C, self.live = d.reshape(-1), C.reshape(-1), live.reshape(-1)
        # α_k = Φ̃ α_{k−1} + (full-interval response for old onsets, partial for the new ones)
        full = np.repeat(B[:, :, 0][:, None, :, None], Wn, axis=1).repeat(q, axis=3).reshape(n, -1)
        full = full.reshape(n, Wn, J, q)
        full[:, 0] = B                                   # age 0: the partial first interval
        full = full.reshape(n, -1)
        Al[:] = Phi @ Al + full
        Bp = Phi @ Be
        G = H @ (Al - Bp)                                # (ny, M)
        fs = [jj for jj, j in enumerate(cfg.jumps) if j == "f_s"]
        if fs:                                           # f_s: a constant measurement offset
            g = G.reshape(-1, Wn, J, q)
            g[1, :, fs[0], :] += 1.0 / self.alpha_s
        Si = np.linalg.inv(S)
        SG = Si @ G
        self.d += SG.T @ r
        self.C += np.einsum("ij,ij->j", G, SG)
        Be[:] = Bp + K @ G
        self.k += 1
        return self._evidence()

    def _evidence(self) -> GLREvidence:
        J, Wn, q = self.J, self.Wn, self.q
        C = np.where(self.live & (self.C > 0), self.C, np.inf)
        ell = (self.d ** 2 / C).reshape(Wn, J, q)
        nu = (self.d / C).reshape(Wn, J, q)
        L = np.zeros(J)
        V = np.zeros(J)
        A = np.zeros(J, int)
        F = np.zeros(J)
        for jj in range(J):
            e = ell[:, jj, :]
            i = int(np.argmax(e))
            a, f = divmod(i, q)
            L[jj] = e[a, f]
            V[jj] = nu[a, jj, f]
            A[jj] = a
            F[jj] = f / q
        return GLREvidence(self.cfg.jumps, L, V, A, F)


@dataclass
class LedgerConfig:
    """Settings of :class:`GLRLedger`.

    event: ℓ (the largest over the window and the jump types) that opens a decision.
    decide: samples after the estimated onset at which the pending event is classified
        (the gear transient lasts 3–4 samples).
    penalty_fault, penalty_load: log-likelihood cost (in ℓ units, 2·log) of a hypothesis
        with a free size — a new fault, a new load — against one whose size the ledger
        knows (the end of the open fault, the removal of the open load); they also carry
        the prior odds of the two (faults are rarer than loads).
    penalty_overlap: extra cost of a second load while one is open.
    penalty_assist: extra cost of an assisting load (Q_l < 0: a positive current-equivalent
        step, the sign of the usual current fault).
    histories: how many alternative event histories are kept (multiple-hypothesis
        bookkeeping: a wrong label is revised when a later event fits another history
        better).
    direction: +1 / −1: only current faults of that sign are hypothesised (the actuator's
        one-sided test; a negative current step beside the usual load is the same-sign
        case); 0: either sign.
    shape_weight: weight τ ∈ [0, 1] of the transient's evidence between the types: the
        scores use ``ℓ_max + τ·(ℓ_j − ℓ_max)`` (1: the GLR's ℓ_j as they are; 0: the types
        are told apart by the bookkeeping and the sizes only). The soft model's transient
        differs from the complex plant's (backlash, stiction), most at load removals.
    size_spread: relative spread σ_r of a known size (the open load's or fault's, as
        estimated at its onset): the end hypothesis is scored with the size marginalised
        over N(−X, (σ_r·X)²), ``ℓ − C(ν̂ + X)²/(1 + C σ_r² X²)``, so a relative size error
        costs ≈ (error/σ_r)² whatever the step's ℓ (0: the size is taken as exact)."""

    event: float = 8.0
    decide: int = 4
    penalty_fault: float = 6.0
    penalty_load: float = 2.0
    penalty_overlap: float = 8.0
    penalty_assist: float = 8.0
    histories: int = 12
    direction: int = 1
    shape_weight: float = 0.3
    size_spread: float = 0.1

    def __post_init__(self):
        if not self.event > 0:
            raise ValueError(f"glr.event: {self.event!r} must be > 0")
        if int(self.decide) < 0:
            raise ValueError(f"glr.decide: {self.decide!r} must be ≥ 0 samples")
        for k in ("penalty_fault", "penalty_load", "penalty_overlap", "penalty_assist"):
            if not getattr(self, k) >= 0:
                raise ValueError(f"glr.{k}: {getattr(self, k)!r} must be ≥ 0")
        if int(self.histories) < 1:
            raise ValueError(f"glr.histories: {self.histories!r} must be ≥ 1")
        if self.direction not in (-1, 0, 1):
            raise ValueError(f"glr.direction: {self.direction!r} must be -1, 0 or 1")
        if not self.size_spread >= 0:
            raise ValueError(f"glr.size_spread: {self.size_spread!r} must be ≥ 0")
        if not 0.0 <= self.shape_weight <= 1.0:
            raise ValueError(f"glr.shape_weight: {self.shape_weight!r} must be in [0, 1]")
        self.decide, self.histories = int(self.decide), int(self.histories)


@dataclass
class LedgerDecision:
    """One classified event of the best history: its time, onset time, hypothesis
    (``fault_onset``, ``fault_end``, ``load_onset``, ``load_removal``), the size ν̂ (A,
    current-equivalent for a load), ℓ_fa and ℓ_Ql, and the scores of the hypotheses of the
    history it extended."""

    t: float
    onset: float
    kind: str
    size: float
    ell_fa: float
    ell_ql: float
    scores: dict


@dataclass
class _History:
    score: float
    fault: float | None
    load: float | None
    labels: tuple


class GLRLedger:
    """Bookkeeping of open events on the GLR's decisions (issue 15, candidate 2).

    A *history* holds at most one open current fault F and the open load L (sizes in A, the
    load current-equivalent: Q_l = −15·L N·m) and a cumulative log-likelihood score. When
    the GLR's ℓ exceeds ``event``, the event is classified ``decide`` samples after its
    estimated onset: every history branches into the hypotheses its open events allow,
    scored by ℓ at the hypothesis's size (``ℓ_j − C_j (ν̂_j − ν)²``, ``C_j = ℓ_j/ν̂_j²``):

    - a new fault: f_a step of free size (sign ``direction``), ``ℓ_fa − penalty_fault``;
    - the end of the open fault: an f_a step of −F;
    - a new load: Q_l step of free size, ``ℓ_Ql − penalty_load`` (plus
      ``penalty_overlap`` beside an open load);
    - the removal of the open load: a Q_l step of −L.

    A load's removal is thus the load-type jump opposite to the open load, a fault's end
    the current-type jump opposite to the open fault. The ``histories`` best branches are
    kept (one per open-event state), so a label that a later event contradicts is revised.
    After a decision the GLR restarts. :attr:`statistic` is the score of the best history
    with a fault open minus that of the best without (0 when the best has none): the log-
    likelihood ratio of "a current fault is present", the current alarm's statistic."""

    def __init__(self, glr: InnovationGLR, config: LedgerConfig | None = None):
        self.glr = glr
        self.cfg = config or LedgerConfig()
        if "f_a" not in glr.cfg.jumps or "Q_l" not in glr.cfg.jumps:
            raise ValueError("glr ledger: the GLR must test both f_a and Q_l steps")
        self._ia = glr.cfg.jumps.index("f_a")
        self._iq = glr.cfg.jumps.index("Q_l")
        self.reset()

    def reset(self) -> None:
        self.glr.reset()
        self.hist = [_History(0.0, None, None, ())]
        self.statistic = 0.0
        self.pending = False
        self.decisions: list = []
        self._t = []

    @property
    def best(self) -> _History:
        return self.hist[0]

    @property
    def fault(self):
        return self.best.fault

    @property
    def load(self):
        return self.best.load

    def step(self, t: float, y, u):
        """One filter + GLR step and the ledger's update: (StepResult, GLREvidence)."""
        res, ev = self.glr.step(t, y, u)
        self._t.append(float(t))
        if len(self._t) > self.glr.Wn + 2:
            del self._t[0]
        self.observe(float(t), ev)
        return res, ev

    def observe(self, t: float, ev: GLREvidence) -> None:
        c = self.cfg
        ia, iq = self._ia, self._iq
        la, lq = float(ev.ell[ia]), float(ev.ell[iq])
        if not self.pending and max(la, lq) > c.event:
            self.pending = True
        if not self.pending:
            return
        j = ia if la >= lq else iq
        if int(ev.age[j]) < c.decide and int(ev.age[j]) < self.glr.Wn - 1:
            return
        self._decide(t, ev)

    def _at(self, ell: float, nu: float, v: float) -> float:
        """ℓ of a step of size v (relative spread ``size_spread``) at the same onset:
        ``ℓ − C(ν̂ − v)²/(1 + C σ_r² v²)``, C = ℓ/ν̂²."""
        if nu == 0.0:
            return 0.0
        C = ell / (nu * nu)
        sr = self.cfg.size_spread
        return ell - C * (nu - v) ** 2 / (1.0 + C * sr * sr * v * v)

    def _branches(self, h: _History, la, va, lq, vq):
        c = self.cfg
        out = []
        if h.fault is None:
            if c.direction == 0 or va * c.direction > 0:
                out.append(("fault_onset", la - c.penalty_fault, va, h.load))
        else:
            out.append(("fault_end", self._at(la, va, -h.fault), None, h.load))
        pl = c.penalty_load + (c.penalty_assist if vq > 0 else 0.0)
        if h.load is None:
            out.append(("load_onset", lq - pl, h.fault, vq))
        else:
            out.append(("load_onset", lq - pl - c.penalty_overlap, h.fault, h.load + vq))
            out.append(("load_removal", self._at(lq, vq, -h.load), h.fault, None))
        return out

    def _decide(self, t: float, ev: GLREvidence) -> None:
        c = self.cfg
        ia, iq = self._ia, self._iq
        la, va = float(ev.ell[ia]), float(ev.nu[ia])
        lq, vq = float(ev.ell[iq]), float(ev.nu[iq])
        lm, tau = max(la, lq), c.shape_weight
        la, lq = lm + tau * (la - lm), lm + tau * (lq - lm)
        new = {}
        for h in self.hist:
            for kind, s, F, L in self._branches(h, la, va, lq, vq):
                key = (F is None, L is None, None if F is None else round(F, 1),
                       None if L is None else round(L, 1))
                g = _History(h.score + s, F, L, h.labels + (kind,))
                if key not in new or new[key].score < g.score:
                    new[key] = g
        hs = sorted(new.values(), key=lambda g: -g.score)[:c.histories]
        top = hs[0].score
        for g in hs:                      # keep the scores bounded (only differences matter)
            g.score -= top
        self.hist = hs
        best = hs[0]
        kind = best.labels[-1]
        age = int(ev.age[ia if kind.startswith("fault") else iq])
        ts = self._t
        onset = ts[max(0, len(ts) - 1 - age)] if ts else t
        size = va if kind.startswith("fault") else vq
        sc = {k: s for k, s, _, _ in self._branches(self.hist[0], la, va, lq, vq)}
        self.decisions.append(LedgerDecision(t, onset, kind, size, la, lq, sc))
        without = [g.score for g in hs if g.fault is None]
        if best.fault is None:
            self.statistic = 0.0
        else:
            self.statistic = best.score - (max(without) if without else -math.inf)
            if not math.isfinite(self.statistic):
                self.statistic = 1e3
        self.pending = False
        self.glr.restart()
