"""The position-sensor ``offset`` rule and the ekf_nl_shift sensor design (issue 15): an offset
that goes away returns the sensor to OK within 0.2 s, what the removal leaves behind does not
raise a new alarm, a held offset stays alarmed, and bad settings give a clear error.
Deterministic: synthetic streams with fixed seeds and one simulated run on a calibration seed."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fdi_ros.detection.calibrate import detector_yaml
from fdi_ros.detection.detector import OK, Detector, DetectorConfigError, FaultRule, rules_from_params

T = 0.01


def _rule(rule="offset", **kw):
    d = {"rule": rule, "C": 0.007, "tau": 1.0, "on_count": 2, "off_count": 2, "warmup": 0.0}
    d.update(kw)
    return FaultRule.from_dict("position_sensor", d)


def _stream(values, rule):
    det = Detector([rule])
    out = [det.step(k * T, {"f_s": (float(v), 0.01)})[0] for k, v in enumerate(values)]
    return np.array([s.active for s in out]), out


def _offset_then(after, size=0.1, n_before=300, n_hold=80, n_after=200, seed=3):
    """f̂_s: white noise of 1.5 mrad, an offset ramped in over 20 samples, held, then removed
    to the level ``after`` (what the estimator is left with)."""
    rng = np.random.default_rng(seed)
    ramp = np.linspace(0.0, size, 21)[1:]
    x = np.concatenate([np.zeros(n_before), ramp, np.full(n_hold, size), np.full(n_after, after)])
    return x + 0.0015 * rng.standard_normal(x.size), n_before, n_before + 20 + n_hold


def test_offset_rule_detects_and_clears_within_0_2_s():
    x, on, end = _offset_then(0.0)
    act, st = _stream(x, _rule())
    assert not act[:on].any()
    first = on + int(np.argmax(act[on:]))
    assert (first - on) * T <= 0.07
    assert act[first:end].all()
    assert not act[end + 20:].any() and st[-1].level == OK


def test_undershoot_after_the_removal_does_not_alarm_after_the_clear():
    """The removal leaves f̂_s 9 mrad below the pre-fault baseline (more than C): the
    offset rule re-anchors at the clear and stays quiet; the plain level rule with the
    same C and baseline raises a new alarm there (the failure the offset rule removes)."""
    x, on, end = _offset_then(-0.009)
    act, st = _stream(x, _rule())
    cleared = end + int(np.argmin(act[end:]))
    assert (cleared - end) * T <= 0.2
    assert not act[cleared:].any() and st[-1].level == OK
    lvl, _ = _stream(x, _rule("level"))
    assert lvl[end + 30:].any()


def test_wander_during_the_hold_does_not_latch_the_alarm():
    """The estimate wandered 12 mrad during the hold (more than C): after the removal it is
    still 12 mrad off the frozen baseline. The alarm clears because that is below half the
    level the alarm reached, and does not come back."""
    x, on, end = _offset_then(0.012)
    act, _ = _stream(x, _rule())
    assert act[end - 1]
    assert not act[end + 20:].any()
    lvl, _ = _stream(x, _rule("level"))
    assert lvl[-1]                 # the level rule with a frozen baseline stays latched


def test_a_held_offset_stays_alarmed():
    x, on, end = _offset_then(0.0, n_hold=3000)
    act, _ = _stream(x, _rule())
    first = on + int(np.argmax(act[on:]))
    assert act[first:end].all()


def test_offset_rule_settings_are_validated():
    with pytest.raises(DetectorConfigError, match=r"position_sensor\.clear_fraction"):
        _rule(clear_fraction=1.5)
    with pytest.raises(DetectorConfigError, match=r"position_sensor\.C"):
        FaultRule.from_dict("position_sensor", {"rule": "offset"})
    with pytest.raises(DetectorConfigError, match=r"position_sensor\.tau"):
        _rule(tau=-1.0)


def test_calibrate_writes_the_offset_settings_back():
    import yaml
    r = dataclasses.replace(_rule(clear_fraction=0.4), C=0.00712)
    doc = yaml.safe_load(detector_yaml([r]))["/**/detector"]["ros__parameters"]
    sec = doc["position_sensor"]
    assert sec["rule"] == "offset" and sec["tau"] == 1.0 and sec["clear_fraction"] == 0.4
    back = rules_from_params(doc)[0]
    assert back.rule == "offset" and back.C == pytest.approx(0.0071) and back.clear_fraction == 0.4


def test_shift_preset_large_offset_removal_and_long_hold():
    """ekf_nl_shift + detector_ekf_nl_shift on a set-4 run (calibration seed) with loads and
    reference moves: a 112 mrad offset held 1 s and a -90 mrad offset held 5 s are detected,
    stay alarmed while held, clear within 0.2 s of their removal and raise no alarm after."""
    from fdi_ros.evaluation import episodes as E
    from fdi_ros.evaluation.runner import run
    from fdi_ros.sim import shift
    from fdi_ros.sim.shift import Episode
    from fdi_ros.tools.common import load_estimator, load_rules

    sc = shift.draw(4, 10060, 30.0, purpose="calibration", n_current=(0, 0), n_sensor=(0, 0))
    eps = list(sc.episodes) + [Episode("position_sensor", 5.0, 6.2, 0.1125, 0.2),
                               Episode("position_sensor", 12.0, 17.2, -0.09, 0.2)]
    sc = dataclasses.replace(sc, episodes=tuple(sorted(eps, key=lambda e: e.onset)))
    sim = shift.simulate_shift(sc)
    rr = run(sim, load_estimator("ekf_nl_shift"), load_rules("detector_ekf_nl_shift"))
    s = E.score_run(rr.t, rr.active, sc.fault_episodes(), sc.moves())["position_sensor"]
    assert s["n_episodes"] == 2
    act = rr.active["position_sensor"]
    for e in s["episodes"]:
        assert e["detected"] and e["delay"] <= 0.1, e
        assert e["cleared"] and e["clear_time"] <= 0.2, e
        held = (rr.t >= e["onset"] + 0.2) & (rr.t < e["end"])
        assert act[held].mean() > 0.99, e
    assert s["false_alarm_samples"] == 0, s["false_alarm_episodes"]
