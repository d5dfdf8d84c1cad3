"""The ``steps`` detector rule (fdi_ros/detection/steps.py) on scripted f̂_a sequences.

Each sequence is a piecewise-constant current-equivalent signal (loads lower f̂_a, current
faults raise it) with a first-order approach to every step (as the filter's estimate
converges) and fixed-seed noise, fed through :class:`Detector` at 100 Hz.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fdi_ros.detection.detector import Detector, DetectorConfigError, FaultRule

T = 0.01
BASE = dict(param="f_a", rule="steps", C=1.0, direction=1, load_sign=-1, tau=0.3, event=1.0,
            sigma_split=0.5, sigma_sat=3.0, cost_open=0.3, on_count=2, off_count=1, warmup=0.1)


def _rule(**kw):
    return FaultRule.from_dict("actuator_current", {**BASE, **kw})


def _signal(steps, duration, seed=0, noise=0.1):
    """f̂_a: the sum of (time, size) steps, each approached with a 2-sample time constant."""
    t = np.arange(int(round(duration / T))) * T
    x = np.zeros_like(t)
    for t0, size in steps:
        on = t >= t0 - 1e-9
        x[on] += size * (1.0 - np.exp(-(t[on] - t0 + T) / (2 * T)))
    return t, x + np.random.default_rng(seed).normal(0.0, noise, t.size)


def _run(rule, t, x, sat=None):
    det = Detector([rule])
    act = np.zeros(t.size, bool)
    for k in range(t.size):
        est = {"f_a": (float(x[k]), 1.0)}
        if sat is not None:      # the drive demand Kr·(n_f − n_m + i2/τi) at or below the limit
            est.update(n_f=(100.0 if sat[k] else 0.0, 1.0), n_m=(0.0, 1.0), i2=(0.0, 1.0))
        act[k] = det.step(float(t[k]), est)[0].active
    return act


def _intervals(t, act):
    edges = np.flatnonzero(np.diff(np.r_[0, act.astype(int), 0]))
    return [(round(t[a], 2), round(t[b - 1], 2)) for a, b in zip(edges[::2], edges[1::2])]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_load_that_comes_and_goes_raises_nothing(seed):
    t, x = _signal([(1.0, -5.0), (3.0, +5.0), (4.0, -7.0), (4.6, +7.0)], 6.0, seed)
    assert not _run(_rule(), t, x).any()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_current_fault_alarms_fast_and_clears_fast(seed):
    t, x = _signal([(1.0, +2.5), (2.0, -2.5)], 3.0, seed)
    act = _run(_rule(), t, x)
    (on, off), = _intervals(t, act)
    assert 1.0 < on <= 1.05 and 1.99 <= off <= 2.05


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_fault_beside_a_load_is_told_from_the_load(seed):
    # a 5 A load, a 2.5 A fault during it, the fault ends, then the load goes
    t, x = _signal([(1.0, -5.0), (1.5, +2.5), (2.5, -2.5), (3.0, +5.0)], 4.0, seed)
    act = _run(_rule(), t, x)
    (on, off), = _intervals(t, act)
    assert 1.5 < on <= 1.55 and 2.49 <= off <= 2.55


@pytest.mark.parametrize("seed", [0, 1])
def test_a_fault_that_persists_stays_alarmed(seed):
    # open items age (cost_open per second) only up to their own prior cost: without that
    # floor the booking "the onset was a re-split" overtook this fault after about a minute
    t, x = _signal([(1.0, +2.5)], 150.0, seed)
    act = _run(_rule(), t, x)
    (on, off), = _intervals(t, act)
    assert 1.0 < on <= 1.05 and off == pytest.approx(t[-1])


@pytest.mark.parametrize("seed", [0, 1])
def test_a_load_held_for_minutes_leaves_without_an_alarm(seed):
    # the same floor for loads: a load held long is still booked when it goes, so its
    # removal is not read as a new fault
    t, x = _signal([(1.0, -3.0), (151.0, +3.0)], 153.0, seed)
    assert not _run(_rule(), t, x).any()


def test_numpy_scalars_give_what_floats_give():
    # a fault beside a load (both open at once, each ageing): the bookings' costs and the
    # statistic are the same for numpy scalars as for floats (numpy's bools would add as OR)
    t, x = _signal([(1.0, -5.0), (1.5, +2.5)], 2.4, 0)
    out = []
    for conv in (float, np.float64):
        det = Detector([_rule()])
        stat = [det.step(conv(t[k]), {"f_a": (conv(x[k]), conv(1.0))})[0].statistic
                for k in range(t.size)]
        hyps = det._st["actuator_current"].ledger.hyps
        assert len(hyps) > 1 and any(h[1] and h[2] for h in hyps)
        out.append((stat, [tuple(map(float, h)) for h in hyps]))
    assert out[0] == out[1]


def test_a_transient_is_not_a_step():
    t, x = _signal([], 2.0, 0)
    x[100:102] += 3.0            # two samples of a transient, then back
    assert not _run(_rule(), t, x).any()


def test_a_step_at_the_current_limit_is_a_re_split():
    t, x = _signal([(1.0, +2.5)], 2.0, 0)
    sat = np.zeros(t.size, bool)
    sat[99:101] = True           # the embedded drive demand reaches the limit as the step starts
    assert _run(_rule(), t, x).any()
    assert not _run(_rule(sat_demand=[0.1, 0.03, 9.0]), t, x, sat).any()


def test_settings_apply_from_the_next_sample():
    # the rule object is read at every sample: a detector rebuilt with a new rule and the old
    # state (what a live parameter change does) decides with the new setting at once
    t, x = _signal([(1.0, +2.5)], 2.0, 0)
    det = Detector([_rule()])
    for k in range(90):
        det.step(float(t[k]), {"f_a": (float(x[k]), 1.0)})
    new = Detector([_rule(cost_fault=1e6)])
    new._st = det._st
    act = [new.step(float(t[k]), {"f_a": (float(x[k]), 1.0)})[0].active for k in range(90, t.size)]
    assert not any(act)


def test_the_status_reports_the_bookings():
    t, x = _signal([(1.0, -5.0)], 2.0, 0)
    det = Detector([_rule()])
    for k in range(t.size):
        s = det.step(float(t[k]), {"f_a": (float(x[k]), 1.0)})[0]
    assert s.values["booked_load"] == pytest.approx(-5.0, abs=0.5)
    assert s.values["booked_fault"] == 0.0 and s.values["evidence"] < 0


@pytest.mark.parametrize("value, needle", [([0.1, 0.03], "three positive numbers"),
                                           ([0.1, -0.03, 9.0], "three positive numbers")])
def test_sat_demand_is_checked(value, needle):
    with pytest.raises(DetectorConfigError, match=needle):
        _rule(sat_demand=value)


def test_steps_needs_C():
    d = dict(BASE)
    del d["C"]
    with pytest.raises(DetectorConfigError, match="C"):
        FaultRule.from_dict("actuator_current", d)


def test_rule_fields_round_trip_through_the_calibrate_writer():
    import yaml

    from fdi_ros.detection.calibrate import detector_yaml
    from fdi_ros.detection.detector import rules_from_params

    r = _rule(sat_demand=[0.1, 0.03, 9.0], cost_fault=7.0)
    text = detector_yaml([r])
    params = next(iter(yaml.safe_load(text).values()))["ros__parameters"]
    back = rules_from_params(params)[0]
    assert dataclasses.replace(back, label=r.label, unit=r.unit) == r


def test_calibrate_keeps_the_steps_C_and_counts_the_runs_above_it(tmp_path, capsys):
    import yaml

    from fdi_ros.cli import main

    out = tmp_path / "det.yaml"
    rc = main(["calibrate", "--estimator", "ekf_nl_shift", "--template", "detector_ekf_nl_shift",
               "--sets", "3", "--seeds", "1", "--variants", "2", "--out", str(out)])
    text = capsys.readouterr()
    assert rc == 0, text.err
    sec = yaml.safe_load(out.read_text())["/**/detector"]["ros__parameters"]["actuator_current"]
    assert sec["rule"] == "steps" and sec["C"] == 1.0
    assert "rule steps keeps C = 1" in text.out + text.err and "of 6 fault-free runs" in text.out + text.err
    # no fault-free run moved the booked fault: said so, not "in None"
    assert "max fault-free statistic 0 in every run" in text.out and "in None" not in text.out
