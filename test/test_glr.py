"""The Willsky–Jones innovation GLR and its event ledger (fdi_ros.estimation.glr).

On data from the filter's own soft model (set-3 noise, fixed seeds) a current step and a
load step of the same steady-state size are told apart by the gear transient; a load that
comes and goes is booked as a load onset and its removal and raises no current alarm; a
current fault's end clears it. The filter quantities read from the compiled backend equal
the NumPy recomputation. Bad settings give one-line errors naming the setting."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fdi_ros.estimation.ekf import ParameterEKF
from fdi_ros.estimation.glr import (FilterTap, GLRConfig, GLRLedger, InnovationGLR, LedgerConfig)
from fdi_ros.evaluation.runner import measurement_arrays
from fdi_ros.sim.actuator_sim import simulate
from fdi_ros.sim.scenario import Scenario
from fdi_ros.tools.common import load_estimator

NOISE = dict(sigma_n=0.3, sigma_s=0.002, sigma_d=1.0)


def _soft(seed=7, **kw):
    base = dict(name="glr_test", model="soft", duration=2.0, reference=((0.0, 0.0), (0.3, 0.05)),
                F_s=0.0, F_a=0.0, fa_on=1.0, Q_l=0.0, load_on=1.0, load_off=float("inf"), seed=seed)
    base.update(NOISE)
    base.update(kw)
    return simulate(Scenario(**base), backend="numpy")


def _run_glr(sim, **gkw):
    g = InnovationGLR(ParameterEKF(load_estimator("ekf_nl")), GLRConfig(**gkw))
    t, Y, U = measurement_arrays(sim, 0.978)
    out = []
    for k in range(len(t)):
        _, ev = g.step(float(t[k]), Y[k], U[k])
        out.append(ev)
    return t, out


@pytest.mark.parametrize("seed", [7, 8])
def test_current_and_load_step_of_equal_size_are_told_apart(seed):
    # +4 A of current fault and −60 N·m of load (Q_l = −15·4): the same steady state. At 2 A
    # the evidence is ≈ 1 (ℓ units) on this filter: 16/20 loads right (docs/CONTINUOUS_DESIGN.md)
    k0 = 100 + 1 + 4                     # onset 1.0 s: the step is in interval (99, 100]; +4 samples
    t, ev_fa = _run_glr(_soft(seed, F_a=4.0))
    _, ev_ql = _run_glr(_soft(seed, Q_l=-60.0))
    la, na, _ = ev_fa[k0].of("f_a")
    lq_a, _, _ = ev_fa[k0].of("Q_l")
    lq, nq, _ = ev_ql[k0].of("Q_l")
    la_q, _, _ = ev_ql[k0].of("f_a")
    assert la > 20 and lq > 20                      # both steps are detected
    assert la > lq_a                                # the current step: f_a explains it better
    assert lq > la_q                                # the load step: Q_l explains it better
    assert na == pytest.approx(4.0, rel=0.3) and nq == pytest.approx(4.0, rel=0.3)
    # no event before the onset: ℓ stays at the noise level
    assert max(max(e.ell) for e in ev_fa[20:95]) < 8.0


def test_removal_of_a_load_raises_no_current_alarm_and_a_fault_clears():
    t, Y, U = measurement_arrays(_soft(11, Q_l=60.0, load_on=0.8, load_off=1.5), 0.978)
    led = GLRLedger(InnovationGLR(ParameterEKF(load_estimator("ekf_nl"))), LedgerConfig())
    stat = [led.step(float(t[k]), Y[k], U[k]) and led.statistic for k in range(len(t))]
    kinds = [d.kind for d in led.decisions]
    assert kinds == ["load_onset", "load_removal"], kinds
    assert max(stat) == 0.0 and led.fault is None and led.load is None
    assert led.decisions[0].size == pytest.approx(-4.0, rel=0.3)     # −60/15 A equivalent

    t, Y, U = measurement_arrays(_soft(12, F_a=2.0, fa_on=0.8, fa_off=1.5), 0.978)
    led = GLRLedger(InnovationGLR(ParameterEKF(load_estimator("ekf_nl"))), LedgerConfig())
    stat = np.array([led.step(float(t[k]), Y[k], U[k]) and led.statistic for k in range(len(t))])
    assert [d.kind for d in led.decisions] == ["fault_onset", "fault_end"]
    on = np.flatnonzero(stat > 0)
    assert t[on[0]] - 0.8 <= 0.06                    # decided 4 samples after the onset
    assert 1.5 <= t[on[-1]] + 0.01 <= 1.56           # cleared within 0.06 s of the end
    assert stat[-1] == 0.0


def test_tap_of_the_compiled_backend_equals_the_numpy_recomputation():
    pytest.importorskip("numba")
    sim = _soft(3, F_a=2.0, duration=1.2)
    t, Y, U = measurement_arrays(sim, 0.978)
    cfg = load_estimator("ekf_nl")
    fast = ParameterEKF(dataclasses.replace(cfg, backend="numba"))
    slow = ParameterEKF(dataclasses.replace(cfg, backend="numpy"))
    assert fast.backend.name == "numba" and slow.backend.name == "numpy"
    tf, ts = FilterTap(fast), FilterTap(slow)
    for k in range(len(t)):
        tf.before()
        ts.before()
        a = tf.after(fast.step(float(t[k]), Y[k], U[k]))
        b = ts.after(slow.step(float(t[k]), Y[k], U[k]))
        if k == 0:
            continue
        for x, y in zip(a, b):
            np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("kw, msg", [
    (dict(window=0), "glr.window"),
    (dict(subsample=0), "glr.subsample"),
    (dict(jumps=("f_a", "x")), "glr.jumps"),
    (dict(load_per_amp=-1.0), "glr.load_per_amp"),
])
def test_bad_glr_settings_name_the_setting(kw, msg):
    with pytest.raises(ValueError, match=msg):
        GLRConfig(**kw)


@pytest.mark.parametrize("kw, msg", [
    (dict(event=0.0), "glr.event"),
    (dict(direction=2), "glr.direction"),
    (dict(shape_weight=1.5), "glr.shape_weight"),
    (dict(size_spread=-0.1), "glr.size_spread"),
    (dict(histories=0), "glr.histories"),
    (dict(penalty_fault=-1.0), "glr.penalty_fault"),
])
def test_bad_ledger_settings_name_the_setting(kw, msg):
    with pytest.raises(ValueError, match=msg):
        LedgerConfig(**kw)


def test_glr_refuses_a_model_without_the_gear():
    with pytest.raises(ValueError, match="soft actuator model"):
        InnovationGLR(ParameterEKF(load_estimator("ekf_l")))
