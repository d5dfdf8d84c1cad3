"""Probe: does the transient after a step tell a load step from a current step on the complex
plant, when the hypotheses are simulated with a plant model (issue 15, "honest isolation")?

For every isolated step in shift runs (calibration seeds 10000 up, sets 3 and 4; no other
step within 0.15 s): load onsets and removals, current-fault onsets and ends. From the state
at the last sample before the step, the model (``--model complex``: the simulator's own
plant with backlash and stiction, 200 semi-implicit Euler sub-steps per sample; ``soft``:
the filter's model, RK4, 20 sub-steps) predicts the measured motor speed n_m over
``--window`` samples under two hypotheses of the same steady-state size d (the true step):
a current step of d A, and a load step of −15·d N·m (N·Kq = 15 N·m/A); the onset's phase
within the sample is a nuisance (8 phases, the best taken). The log-likelihood ratio is
(SSE_load − SSE_current)/σ_n² (> 0: current). ``--start true`` starts from the plant's true
state and true pre-step f_a and Q_l (what the transient can tell at best); ``--start ekf``
from the ``ekf_nl_shift`` posterior, with the true pre-step f_a and Q_l (what a ledger that
booked them right would have) and the gear twist that Q_l implies; ``--start balance`` also
sets the integrator from the current balance of that f_a and Q_l (and, with no load, takes
the backlash side as a nuisance); ``--start ledger`` runs the test as a detector would, at
the shipped ``steps`` rule's settled events with its bookings (``_ledger_job``); ``--start
fit`` as ``ledger``, with the gear's twist, load speed and integrator fitted on a grid to the
6 samples before the onset (``_fit_pre``); ``--start joint`` fits that grid, the phase and the
size per hypothesis to the samples before and after the onset together (``_joint``). Uses the ground truth
throughout: a design probe, not a detector. Results: docs/CONTINUOUS_DESIGN.md, "The
transient from a plant model".

    python bench/transient_probe.py --runs 4 --model complex --start true
"""
from __future__ import annotations

import argparse
import math
import sys
from concurrent.futures import ProcessPoolExecutor

import fdi_ros  # noqa: F401  (one BLAS thread, before numpy)
import numpy as np

PHASES = np.linspace(0.0, 1.0, 8, endpoint=False)
KINDS = ("load_on", "load_off", "cur_on", "cur_off")
LOAD_PER_AMP = 15.0          # N·Kq [N·m/A]


def _events(sc):
    ev = []
    for e in sc.episodes:
        if e.kind == "load":
            ev += [("load_on", e.onset, -e.size / LOAD_PER_AMP), ("load_off", e.end, e.size / LOAD_PER_AMP)]
        elif e.kind == "actuator_current":
            ev += [("cur_on", e.onset, e.size), ("cur_off", e.end, -e.size)]
    ev.sort(key=lambda x: x[1])
    return [x for i, x in enumerate(ev)
            if not ((i > 0 and x[1] - ev[i - 1][1] < 0.15) or (i + 1 < len(ev) and ev[i + 1][1] - x[1] < 0.15))]


def _job(args):
    setn, seed, window, model_kind, start, duration = args
    if start in ("ledger", "fit", "joint"):
        return _ledger_job(args)
    from fdi_ros.models.actuator import ActuatorParams, make_model
    from fdi_ros.models.base import Integrator
    from fdi_ros.sim import shift

    sc = shift.draw(setn, seed, duration, purpose="calibration")
    sim = shift.simulate_shift(sc)
    q = ActuatorParams().with_(limit_width=0.5)
    model = make_model(model_kind, q)
    nsub = 200 if model_kind == "complex" else 20
    h = sc.T / nsub
    rk4 = Integrator("rk4", 1)
    if start in ("ekf", "balance"):
        from fdi_ros.evaluation.runner import run
        from fdi_ros.tools.common import load_estimator, load_rules
        rr = run(sim, load_estimator("ekf_nl_shift"), load_rules("detector_ekf_nl_shift"))
        ix = [rr.names.index(n) for n in ("n_f", "i2", "n_m", "n_l", "s0", "s_l")]
    nph = len(PHASES)
    out = []
    for kind, te, d in _events(sc):
        k0 = int(np.searchsorted(sim.t, te)) - 1
        if k0 < 1 or k0 + 1 + window > len(sim.t):
            continue
        fa0, ql0 = float(sim.f_a[k0]), float(sim.Q_l[k0])
        if start == "true":
            x0 = sim.x_true[k0].copy()
        else:
            x0 = rr.z[k0][ix].copy()       # i2 tracks the plant's integrator; the twist is Q_l's
            beta = q.beta if model_kind == "complex" else 0.0
            x0[3] = x0[2] / q.N
            if start == "balance":
                # the integrator from the current balance of the booked load and fault
                e = x0[0] - x0[2]
                x0[1] = (ql0 / LOAD_PER_AMP - fa0 - q.Kr * e) * q.taui / q.Kr
            x0[5] = x0[4] - (ql0 / q.kg + np.sign(ql0) * beta)
        X = np.repeat(x0[None], 2 * nph, 0)
        if start == "balance" and model_kind == "complex":
            # the side of the backlash: a nuisance (3 values) when the gear carries no load
            tw = x0[4] - x0[5]
            X = np.concatenate([X] + ([X.copy() for _ in range(2)] if abs(ql0) < 1e-9 else []))
            if abs(ql0) < 1e-9:
                X[2 * nph:4 * nph, 5] = x0[4] - (tw + q.beta)
                X[4 * nph:, 5] = x0[4] - (tw - q.beta)
        B = len(X)
        hyp_cur = (np.arange(B) % (2 * nph)) < nph
        ph = PHASES[np.arange(B) % nph]
        pred = np.zeros((B, window))
        for k in range(window):
            u = np.full((B, 1), sim.n_ref[k0 + k])
            for j in range(nsub):
                on = (k + (j + 0.5) / nsub) >= ph
                P = np.zeros((B, 4))
                P[:, 0], P[:, 2] = fa0, ql0
                P[:, 0] += np.where(on & hyp_cur, d, 0.0)                    # current step
                P[:, 2] -= np.where(on & ~hyp_cur, LOAD_PER_AMP * d, 0.0)    # load step
                X = model.step(X, u, P, h) if model_kind == "complex" else rk4(model, X, u, P, h)
            pred[:, k] = X[:, 2]
        sse = ((pred - sim.n_m_meas[k0 + 1:k0 + 1 + window]) ** 2).sum(1)
        out.append((setn, kind, float((sse[~hyp_cur].min() - sse[hyp_cur].min()) / sc.sigma_n ** 2)))
    return out


def _predict(model, q, x0, fa0, ql0, d, nref, meas, sides, sizes, nsub=200):
    """The smallest squared n_m error per hypothesis (current step, load step, no step) over
    the phase, the backlash side (twist offsets ``sides``) and the size factor ``sizes``."""
    grid = [(hy, ph, sd, fz) for hy in range(3) for ph in PHASES for sd in sides
            for fz in (sizes if hy < 2 else (1.0,))]
    hyp = np.array([g[0] for g in grid])
    ph = np.array([g[1] for g in grid])
    dd = d * np.array([g[3] for g in grid])
    X = np.repeat(x0[None], len(grid), 0)
    X[:, 5] -= np.array([g[2] for g in grid])
    h = 0.01 / nsub
    pred = np.zeros((len(grid), len(meas)))
    for k in range(len(meas)):
        u = np.full((len(grid), 1), nref[k])
        for j in range(nsub):
            on = (k + (j + 0.5) / nsub) >= ph
            P = np.zeros((len(grid), 4))
            P[:, 0], P[:, 2] = fa0, ql0
            P[:, 0] += np.where(on & (hyp == 0), dd, 0.0)
            P[:, 2] -= np.where(on & (hyp == 1), LOAD_PER_AMP * dd, 0.0)
            X = model.step(X, u, P, h)
        pred[:, k] = X[:, 2]
    sse = ((pred - meas) ** 2).sum(1)
    return [float(sse[hyp == i].min()) for i in range(3)]


PRE = 6          # --start fit: samples before the step the gear's state is fitted on


def _fit_pre(model, q, x_start, fa0, ql0, nref, meas, nsub=200):
    """The state at the end of ``len(meas)`` samples from ``x_start`` whose predicted n_m fits
    ``meas`` best, over a grid of the states the soft filter does not give: the gear twist
    (±1.5 mrad around the start's), the load speed (±2 rad/s motor-side) and the integrator
    (±0.3 rad)."""
    grid = [(tw, nl, i2) for tw in (-1.5e-3, -0.75e-3, 0.0, 0.75e-3, 1.5e-3)
            for nl in (-2.0, 0.0, 2.0) for i2 in (-0.3, 0.0, 0.3)]
    X = np.repeat(x_start[None], len(grid), 0)
    X[:, 5] -= np.array([g[0] for g in grid])
    X[:, 3] += np.array([g[1] for g in grid]) / q.N
    X[:, 1] += np.array([g[2] for g in grid])
    P = np.zeros((len(grid), 4))
    P[:, 0], P[:, 2] = fa0, ql0
    h = 0.01 / nsub
    sse = np.zeros(len(grid))
    for k in range(len(meas)):
        u = np.full((len(grid), 1), nref[k])
        for _ in range(nsub):
            X = model.step(X, u, P, h)
        sse += (X[:, 2] - meas[k]) ** 2
    return X[int(np.argmin(sse))]


def _joint(model, q, x_start, fa0, ql0, d, nref, meas, npre, sizes, nsub=200):
    """``--start joint``: per hypothesis (current step, load step) the smallest squared n_m
    error over the ``npre`` samples before the step and the samples after it together, over
    the grid of :func:`_fit_pre` (twist, load speed, integrator at the start), the phase and
    the size factor."""
    nui = [(tw, nl, i2) for tw in (-1.5e-3, -0.75e-3, 0.0, 0.75e-3, 1.5e-3)
           for nl in (-2.0, 0.0, 2.0) for i2 in (-0.3, 0.0, 0.3)]
    grid = [(hy, ph, fz, g) for hy in (0, 1) for ph in PHASES for fz in sizes for g in nui]
    hyp = np.array([g[0] for g in grid])
    ph = np.array([g[1] for g in grid])
    dd = d * np.array([g[2] for g in grid])
    X = np.repeat(x_start[None], len(grid), 0)
    X[:, 5] -= np.array([g[3][0] for g in grid])
    X[:, 3] += np.array([g[3][1] for g in grid]) / q.N
    X[:, 1] += np.array([g[3][2] for g in grid])
    h = 0.01 / nsub
    sse = np.zeros(len(grid))
    for k in range(len(meas)):
        u = np.full((len(grid), 1), nref[k])
        kk = k - npre                      # sample index relative to the step's interval
        for j in range(nsub):
            on = (kk + (j + 0.5) / nsub) >= ph if kk >= 0 else np.zeros(len(grid), bool)
            P = np.zeros((len(grid), 4))
            P[:, 0], P[:, 2] = fa0, ql0
            P[:, 0] += np.where(on & (hyp == 0), dd, 0.0)
            P[:, 2] -= np.where(on & (hyp == 1), LOAD_PER_AMP * dd, 0.0)
            X = model.step(X, u, P, h)
        sse += (X[:, 2] - meas[k]) ** 2
    return [float(sse[hyp == 0].min()), float(sse[hyp == 1].min()), math.inf]


def _ledger_job(args):
    """``--start ledger``: at every event the shipped ``steps`` rule settles, as a detector
    would run the test: the booking (L, F) of the rule's best hypothesis before the event,
    the settled step as the size (0.5–1.6 × it, a nuisance), the integrator from that
    booking's current balance, the onset 1 or 2 samples before the event's first sample,
    the backlash side (−β, 0, +β). The true step type is the one within 35 ms before the
    event's first sample (events with none or several are reported apart)."""
    setn, seed, window, model_kind, start, duration = args
    from fdi_ros.detection import steps as S
    from fdi_ros.detection.detector import Detector
    from fdi_ros.evaluation.runner import run
    from fdi_ros.models.actuator import ActuatorParams, make_model
    from fdi_ros.sim import shift
    from fdi_ros.tools.common import load_estimator, load_rules

    sc = shift.draw(setn, seed, duration, purpose="calibration")
    sim = shift.simulate_shift(sc)
    q = ActuatorParams().with_(limit_width=0.5)
    model = make_model("complex", q)
    rules = load_rules("detector_ekf_nl_shift")
    rr = run(sim, load_estimator("ekf_nl_shift"), rules)
    ix = [rr.names.index(n) for n in ("n_f", "i2", "n_m", "n_l", "s0", "s_l")]
    steps = sorted([(e.onset, "load") for e in sc.episodes if e.kind == "load"]
                   + [(e.end, "load") for e in sc.episodes if e.kind == "load"]
                   + [(e.onset, "cur") for e in sc.episodes if e.kind == "actuator_current"]
                   + [(e.end, "cur") for e in sc.episodes if e.kind == "actuator_current"])
    det = Detector(rules)
    out = []
    sides, sizes = (0.0, q.beta, -q.beta), (0.5, 0.7, 0.85, 1.0, 1.15, 1.3, 1.6)
    for k, t in enumerate(rr.t):
        est = {n: (rr.z[k, i], rr.sigma[k, i]) for i, n in enumerate(rr.names)}
        st = det._st.get("actuator_current")
        led = None if st is None else st.ledger
        pend = None if led is None or led.ev is None else (led.ev["m0"], list(led.ev["xs"]), led.hyps[0])
        det.step(float(t), est, float(rr.nis[k]))
        led = det._st["actuator_current"].ledger
        if pend is None or led.ev is not None or len(pend[1]) + 1 < S.SETTLE:
            continue
        m0, xs, book = pend
        L, F = book[1], book[2]
        xs = xs + [est["f_a"][0]]
        d = float(np.median(xs[2:])) - m0
        ks = k - (len(xs) - 1)
        near = [ty for ts, ty in steps if rr.t[ks] - 0.035 <= ts <= rr.t[ks] + 0.001]
        truth = near[0] if len(near) == 1 else ("none" if not near else "multi")
        ql0, fa0 = -LOAD_PER_AMP * L, F
        best = None
        for k0 in (ks - 2, ks - 1):
            if k0 < 0 or k0 + 1 + window > len(rr.t):
                continue
            ks0 = k0 - PRE if start in ("fit", "joint") else k0
            if ks0 < 0:
                continue
            x0 = rr.z[ks0][ix].copy()
            x0[3] = x0[2] / q.N
            x0[1] = (ql0 / LOAD_PER_AMP - fa0 - q.Kr * (x0[0] - x0[2])) * q.taui / q.Kr
            x0[5] = x0[4] - (ql0 / q.kg + np.sign(ql0) * q.beta)
            if start == "joint":
                r = _joint(model, q, x0, fa0, ql0, d, sim.n_ref[ks0:k0 + window],
                           sim.n_m_meas[ks0 + 1:k0 + 1 + window], PRE, sizes)
                if best is None or min(r) < min(best):
                    best = r
                continue
            if start == "fit":
                x0 = _fit_pre(model, q, x0, fa0, ql0, sim.n_ref[ks0:k0], sim.n_m_meas[ks0 + 1:k0 + 1])
            r = _predict(model, q, x0, fa0, ql0, d, sim.n_ref[k0:k0 + window],
                         sim.n_m_meas[k0 + 1:k0 + 1 + window], (0.0,) if start == "fit" else sides, sizes)
            if best is None or min(r) < min(best):
                best = r
        if best is not None:
            out.append((setn, "load_on" if truth == "load" and d < 0 else "load_off" if truth == "load"
                        else "cur_on" if truth == "cur" and d > 0 else "cur_off" if truth == "cur" else truth,
                        (best[1] - best[0]) / sc.sigma_n ** 2))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2, help="runs per set (sets 3 and 4)")
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--window", type=int, default=4, help="samples after the step")
    ap.add_argument("--model", choices=("complex", "soft"), default="complex")
    ap.add_argument("--start", choices=("true", "ekf", "balance", "ledger", "fit", "joint"), default="true")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    jobs = [(s, 10000 + i, a.window, a.model, a.start, a.duration) for i in range(a.runs) for s in (3, 4)]
    with ProcessPoolExecutor(a.jobs) as ex:
        res = [r for rs in ex.map(_job, jobs) for r in rs]
    print(f"model {a.model}, start {a.start}, window {a.window}, {a.runs} runs x {a.duration:g} s per set")
    print("| set | step | n | right type | LLR p5 / p50 / p95 |")
    print("|---|---|---|---|---|")
    for s in (3, 4):
        for kind in KINDS + (("none", "multi") if a.start in ("ledger", "fit", "joint") else ()):
            v = np.array([r[2] for r in res if r[0] == s and r[1] == kind])
            if len(v) and kind in ("none", "multi"):
                print(f"| {s} | {kind} (no single true step) | {len(v)} | – | – |")
            elif len(v):
                right = (v > 0) if kind.startswith("cur") else (v < 0)
                p = np.percentile(v, [5, 50, 95])
                print(f"| {s} | {kind} | {len(v)} | {100 * right.mean():.0f} % | "
                      f"{p[0]:.0f} / {p[1]:.0f} / {p[2]:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
