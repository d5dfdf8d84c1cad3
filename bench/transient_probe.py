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
booked them right would have) and the gear twist that Q_l implies. Uses the ground truth
throughout: a design probe, not a detector. Results: docs/CONTINUOUS_DESIGN.md, "The
transient from a plant model".

    python bench/transient_probe.py --runs 4 --model complex --start true
"""
from __future__ import annotations

import argparse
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
    if start == "ekf":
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
            x0[5] = x0[4] - (ql0 / q.kg + np.sign(ql0) * beta)
            x0[3] = x0[2] / q.N
        X = np.repeat(x0[None], 2 * nph, 0)
        pred = np.zeros((2 * nph, window))
        for k in range(window):
            u = np.full((2 * nph, 1), sim.n_ref[k0 + k])
            for j in range(nsub):
                on = (k + (j + 0.5) / nsub) >= PHASES
                P = np.zeros((2 * nph, 4))
                P[:, 0], P[:, 2] = fa0, ql0
                P[:nph, 0] += np.where(on, d, 0.0)                   # current step
                P[nph:, 2] -= np.where(on, LOAD_PER_AMP * d, 0.0)    # load step
                X = model.step(X, u, P, h) if model_kind == "complex" else rk4(model, X, u, P, h)
            pred[:, k] = X[:, 2]
        sse = ((pred - sim.n_m_meas[k0 + 1:k0 + 1 + window]) ** 2).sum(1)
        out.append((setn, kind, float((sse[nph:].min() - sse[:nph].min()) / sc.sigma_n ** 2)))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2, help="runs per set (sets 3 and 4)")
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--window", type=int, default=4, help="samples after the step")
    ap.add_argument("--model", choices=("complex", "soft"), default="complex")
    ap.add_argument("--start", choices=("true", "ekf"), default="true")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    jobs = [(s, 10000 + i, a.window, a.model, a.start, a.duration) for i in range(a.runs) for s in (3, 4)]
    with ProcessPoolExecutor(a.jobs) as ex:
        res = [r for rs in ex.map(_job, jobs) for r in rs]
    print(f"model {a.model}, start {a.start}, window {a.window}, {a.runs} runs x {a.duration:g} s per set")
    print("| set | step | n | right type | LLR p5 / p50 / p95 |")
    print("|---|---|---|---|---|")
    for s in (3, 4):
        for kind in KINDS:
            v = np.array([r[2] for r in res if r[0] == s and r[1] == kind])
            if len(v):
                right = (v > 0) if kind.startswith("cur") else (v < 0)
                p = np.percentile(v, [5, 50, 95])
                print(f"| {s} | {kind} | {len(v)} | {100 * right.mean():.0f} % | "
                      f"{p[0]:.0f} / {p[1]:.0f} / {p[2]:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
