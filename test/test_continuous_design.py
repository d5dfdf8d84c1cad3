"""Continuous-operation design (issue 15): the ``level`` rule, the ambiguity status and the
``ekf_nl_shift`` presets (known inputs give known alarms; one short shift run clears)."""
import numpy as np
import pytest

from fdi_ros.detection.detector import OK, WARN, ERROR, Detector, DetectorConfigError, FaultRule
from fdi_ros.tools.common import load_estimator, load_rules


def _feed(rule, means, T=0.01):
    det = Detector([rule])
    return [det.step(k * T, {rule.param: (m, 1.0)})[0] for k, m in enumerate(means)]


def test_level_rule_is_in_units_and_ignores_sigma():
    r = FaultRule.from_dict("position_sensor", {"rule": "level", "C": 0.01, "warmup": 0.0})
    det = Detector([r])
    # a huge sigma does not blunt it (the C·sigma test would need 0.01·1000 here)
    out = [det.step(k * 0.01, {"f_s": (m, 1000.0)})[0] for k, m in enumerate([0.0, 0.02, 0.0])]
    assert [s.active for s in out] == [False, True, False]
    assert out[1].bound == pytest.approx(0.01)


def test_level_rule_baseline_follows_slowly_and_offset_removal_returns_to_ok():
    r = FaultRule.from_dict("position_sensor", {"rule": "level", "C": 0.01, "tau": 1.0,
                                                 "on_count": 2, "off_count": 2, "warmup": 0.0})
    # a slow drift to 8 mrad over 2 s (wander) raises nothing; then an offset of 25 mrad for
    # 0.5 s, then removed: alarm during the offset, OK again 2 samples after its removal
    drift = list(np.linspace(0.0, 0.008, 200))
    offset = [0.008 + 0.025] * 50
    back = [0.008] * 20
    st = _feed(r, drift + offset + back)
    act = np.array([s.active for s in st])
    assert not act[:200].any()
    assert act[201:250].all()           # on_count 2: from the second offset sample on
    assert not act[252:].any() and st[-1].level == OK
    # the baseline stayed frozen during the alarm: the statistic is constant, the offset
    # plus the baseline's lag behind the drift (4 mrad/s with tau 1 s: < 4 mrad)
    assert st[240].statistic == pytest.approx(st[202].statistic, abs=1e-12)
    assert 0.025 < st[240].statistic < 0.029


def test_level_rule_needs_C():
    with pytest.raises(DetectorConfigError, match="position_sensor.C"):
        FaultRule.from_dict("position_sensor", {"rule": "level"})


def test_ambiguous_load_reports_both_candidates_at_warn():
    base = {"rule": "load_baseline", "C": 1.0, "direction": 1, "warmup": 0.0, "tau": 0.2}
    plain = FaultRule.from_dict("actuator_current", base)
    amb = FaultRule.from_dict("actuator_current", {**base, "ambiguous_load": 15.0})
    means = [0.0] * 10 + [2.0] * 5
    sp, sa = _feed(plain, means), _feed(amb, means)
    # the alarm itself is the same; only the report differs
    assert [s.active for s in sp] == [s.active for s in sa]
    assert sp[-1].active and sp[-1].level == ERROR and sp[-1].values == {}
    last = sa[-1]
    assert last.active and last.level == WARN
    assert "actuator current or load: ambiguous" in last.message
    assert last.values["candidate_f_a"] == pytest.approx(last.statistic) and 1.8 < last.statistic <= 2.0
    assert last.values["candidate_Q_l"] == pytest.approx(-15.0 * last.values["candidate_f_a"])


def test_ambiguous_load_must_be_a_number():
    with pytest.raises(DetectorConfigError, match="actuator_current.ambiguous_load"):
        FaultRule.from_dict("actuator_current", {"C": 1.0, "ambiguous_load": "yes"})


def test_shift_presets_load_and_rigid_preset_reports_ambiguity():
    cfg = load_estimator("ekf_nl_shift")
    assert cfg.estimate == ("f_a", "f_s")
    assert list(cfg.theta_decay) == [0.002, 0.0]     # a weak anchor of f_a, no forgetting of f_s
    rules = {r.fault: r for r in load_rules("detector_ekf_nl_shift")}
    assert rules["actuator_current"].rule == "steps" and len(rules["actuator_current"].sat_demand) == 3
    assert rules["position_sensor"].rule == "offset" and rules["position_sensor"].tau > 0
    rigid = {r.fault: r for r in load_rules("detector_ekf_l")}
    assert rigid["actuator_current"].ambiguous_load == pytest.approx(15.0)


def test_shift_preset_sensor_offset_clears_in_a_short_shift_run():
    """A 40 s shift run (set-3 noise, calibration seed): every sensor-offset episode is
    detected and its alarm is off again within 0.2 s of the offset's end."""
    from fdi_ros.evaluation import episodes as E
    from fdi_ros.evaluation.runner import run
    from fdi_ros.sim import shift

    sc = shift.draw(3, 10050, 40.0, purpose="calibration")
    sim = shift.simulate_shift(sc)
    rr = run(sim, load_estimator("ekf_nl_shift"), load_rules("detector_ekf_nl_shift"))
    s = E.score_run(rr.t, rr.active, sc.fault_episodes(), sc.moves())["position_sensor"]
    assert s["n_episodes"] >= 1
    for e in s["episodes"]:
        assert e["detected"], e
        assert e["cleared"] and e["clear_time"] <= 0.2, e


def test_shift_preset_current_faults_and_loads_in_a_short_shift_run():
    """A 60 s shift run per set (calibration seeds): every current-fault episode that does not
    start during a load is detected within 0.1 s and cleared within 0.2 s of its end, and no
    false alarm lasts longer than 5 samples (nothing latches; the residual false alarms of the
    rule are short ones at a load's removal, docs/CONTINUOUS_DESIGN.md)."""
    from fdi_ros.evaluation import episodes as E
    from fdi_ros.evaluation.runner import run
    from fdi_ros.sim import shift

    for setn, seed in ((3, 10060), (4, 10061)):
        sc = shift.draw(setn, seed, 60.0, purpose="calibration")
        rr = run(shift.simulate_shift(sc), load_estimator("ekf_nl_shift"), load_rules("detector_ekf_nl_shift"))
        s = E.score_run(rr.t, rr.active, sc.fault_episodes(), sc.moves())["actuator_current"]
        assert s["n_episodes"] >= 1
        for e in s["episodes"]:
            if "load" in e["tags"]:
                continue
            assert e["detected"] and e["delay"] <= 0.1, (setn, e)
            assert e["cleared"] and e["clear_time"] <= 0.2, (setn, e)
        assert all(f["samples"] <= 5 for f in s["false_alarm_episodes"]), (setn, s["false_alarm_episodes"])
        assert s["n_false_alarm_episodes"] <= 1, (setn, s["false_alarm_episodes"])
