"""Probe: a load-aware baseline for the current-fault decision (offline, shipped EKF-NL).

Not shipped; the next candidate rule for the current fault (README, "Where this falls short").
The level test f_a/σ is limited by σ(f_a) ≈ 1 A (the velocity integrator's uncertainty). This
probe decides on s = f̂_a − b in amperes instead, where b is a baseline that follows f̂_a
slowly (time constant TAU) while no load is believed present. A load is believed present
while f̂_a < b − TL, and then b is frozen, so the load going away returns s to about 0 and a
current fault after it shows as s ≈ F_a. Alarm starts are blocked by the shipped detector's
gates (NIS and command gate) and need 3 consecutive samples, as the shipped rule.

It prints the threshold C (1.1 × the largest s over the 400 fault-free calibration runs of
``fdi calibrate``), then per data set the detection rate and median delay over 30 random
variants (evaluation seeds 0–29), the set's own delay, and the variants' fault-free twins
with a false alarm. Usage: python bench/load_baseline_probe.py TAU TL amp|sig
(e.g. 0.5 1.5 amp; ``sig`` divides s by σ(f_a)).
"""
import fdi_ros  # noqa: F401  (one BLAS thread, before numpy)
import math
import sys
import numpy as np
from dataclasses import replace
from fdi_ros.detection.calibrate import rules_from_template
from fdi_ros.estimation.config import EKFConfig
from fdi_ros.evaluation.runner import run
from fdi_ros.paramfile import config_path, load_params
from fdi_ros.tools.calibrate import calibration_runs
from fdi_ros.sim.actuator_sim import simulate
from fdi_ros.sim.scenario import data_set, random_variant
cfg = EKFConfig.from_dict(load_params(config_path("ekf_nl"), "estimator"))
rules = [replace(r, C=math.inf) for r in rules_from_template(load_params(config_path("detector_rules"), "detector"))]
TAU, TL, NORM = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3]   # tau [s], load margin [A], 'amp' or 'sig'
def stat(rr):
    f = "actuator_current"
    fa = rr.z[:, rr.names.index("f_a")]; sg = rr.sigma[:, rr.names.index("f_a")]
    g = rr.gated[f]
    K = len(fa); s = np.zeros(K); b = 0.0; load = False
    a = 0.01 / TAU
    for k in range(K):
        if not np.isfinite(fa[k]): continue
        if fa[k] < b - TL: load = True
        elif load and fa[k] > b - 0.5 * TL: load = False
        if not load and not g[k]:
            d = fa[k] - b
            s[k] = d if NORM == "amp" else d / sg[k]
            b += a * d
        elif g[k] and not load:
            b += a * (fa[k] - b)
    v = s; w = v.copy()
    for j in (1, 2): w[j:] = np.minimum(w[j:], v[:-j]); w[:j] = 0
    w[rr.t < 0.1] = 0
    return w
mx = 0; where = ""
for sim in calibration_runs([1,2,3,4], 10, 40, [1000, 2000]):
    v = stat(run(sim, cfg, rules)).max()
    if v > mx: mx, where = v, sim.scenario.name
C = 1.1 * mx
print(f"tau {TAU} TL {TL} {NORM}: C {C:.2f} (worst {where})", flush=True)
for st in (1, 2, 3, 4):
    scs = [random_variant(data_set(st, seed=i), np.random.default_rng([st, i, 11])) for i in range(30)]
    scs_ff = [s.fault_free() for s in scs]
    d = []
    for sim in simulate(scs + [data_set(st)]):
        w = stat(run(sim, cfg, rules)); on = sim.scenario.fa_on
        hit = np.flatnonzero((w > C) & (sim.t >= on - 1e-9))
        d.append((sim.t[hit[0]] - on) if hit.size else np.nan)
    fa_runs = sum(stat(run(sim, cfg, rules)).max() > C for sim in simulate(scs_ff))
    d = np.array(d)
    print(f" set {st}: detected {np.mean(np.isfinite(d[:-1]))*100:.0f} % median {np.nanmedian(d[:-1]) if np.isfinite(d[:-1]).any() else float('nan'):.3f}; set itself {d[-1]:.2f}; fault-free twins with FA {fa_runs}/30", flush=True)
