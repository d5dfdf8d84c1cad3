"""Detector and evaluation tests: known inputs give known alarm intervals and delays."""
import math

import numpy as np
import pytest

from fdi_ros.bagio.actuator_bag import BagError, read_actuator_bag, write_sim_bag
from fdi_ros.detection.detector import Detector, DetectorConfigError, FaultRule, rules_from_params
from fdi_ros.evaluation.runner import RunResult, intervals, score


def _feed(rule, means, sigmas=None, nis=None, T=0.01):
    det = Detector([rule])
    out = []
    for k, m in enumerate(means):
        s = 1.0 if sigmas is None else sigmas[k]
        out.append(det.step(k * T, {rule.param: (m, s)}, None if nis is None else nis[k])[0])
    return out


def test_threshold_rule_alarms_exactly_while_exceeded():
    r = FaultRule.from_dict("actuator_current", {"C": 2.0, "warmup": 0.0})
    means = [0, 1, 2.5, 3, 1.9, 0, -2.1, 0]
    st = _feed(r, means)
    assert [s.active for s in st] == [False, False, True, True, False, False, True, False]
    assert st[2].onset == pytest.approx(0.02) and st[3].onset == pytest.approx(0.02)
    assert [s.level for s in st][:3] == [0, 0, 2]
    assert st[1].level == 0 and _feed(r, [1.7])[0].level == 1  # 1.7 > 0.8·2: WARN


def test_persistence_counts():
    r = FaultRule.from_dict("actuator_current", {"C": 1.0, "on_count": 2, "off_count": 3, "warmup": 0.0})
    st = _feed(r, [2, 0, 2, 2, 0, 0, 2, 0, 0, 0])
    assert [s.active for s in st] == [False, False, False, True, True, True, True, True, True, False]


def test_warn_messages_say_why_an_exceeding_sample_is_not_an_alarm_yet():
    r = FaultRule.from_dict("actuator_current", {"C": 1.0, "on_count": 2, "off_count": 1, "warmup": 0.0,
                                                 "nis_gate": 10.0, "hold": 1})
    st = _feed(r, [0.9, 2.0, 2.0], nis=[0.0, 0.0, 0.0])
    assert [s.level for s in st] == [1, 1, 2]
    assert "approaching fault threshold (0.9 of 1)" in st[0].message
    assert "above fault threshold (2 > 1), confirming (2 consecutive samples" in st[1].message
    assert "fault detected since t=0.020 s" in st[2].message
    gated = _feed(r, [2.0], nis=[50.0])[0]                    # an innovation spike holds it
    assert gated.level == 1 and gated.gated and "held by a gate" in gated.message


def test_rebase_absorbs_changes_with_nis_spikes():
    r = FaultRule.from_dict("actuator_current", {"rule": "rebase", "C": 1.0, "nis_gate": 50, "hold": 2,
                                                 "warmup": 0.0})
    means = [0, 0, -5, -5, -5, -5, -5, -3, -3]
    nis = [1, 1, 200, 1, 1, 1, 1, 2, 2]
    st = _feed(r, means, nis=nis)
    # the −5 step came with a NIS spike: absorbed; the later +2 change had no spike: alarm
    assert [s.active for s in st] == [False] * 7 + [True, True]
    assert st[7].statistic == pytest.approx(2.0)


def test_one_sided_rebase_ignores_changes_of_the_other_sign():
    r = FaultRule.from_dict("actuator_current", {"rule": "rebase", "C": 1.0, "direction": 1,
                                                 "nis_gate": 50, "hold": 2, "warmup": 0.0})
    st = _feed(r, [0, 0, 0, -3, -3, -3, 2, 2], nis=[1] * 8)
    assert [s.active for s in st] == [False] * 6 + [True, True]
    assert st[4].statistic == pytest.approx(-3.0)


def _load_baseline(**kw):
    d = {"rule": "load_baseline", "C": 1.0, "direction": 1, "tau": 0.0, "load_margin": 1.0,
         "load_clear": 0.5, "on_count": 2, "off_count": 2, "warmup": 0.0}
    d.update(kw)
    return FaultRule.from_dict("actuator_current", d)


def test_load_baseline_ignores_the_load_and_its_removal_but_finds_a_fault_after_it():
    # f_a: 0, a load pulls it to −5 (load believed present, statistic 0), the load's removal
    # brings it back to 0 (a positive step: no alarm), then a +2 A current fault: alarm after
    # two samples above b + C, onset at the second
    r = _load_baseline()
    means = [0, 0, -5, -5, -5, -0.2, 0, 0, 2, 2, 2, 2]
    st = _feed(r, means, sigmas=[9.0] * len(means))   # in amperes: σ plays no part
    assert [s.active for s in st] == [False] * 9 + [True, True, True]
    assert st[9].onset == pytest.approx(0.09)
    assert [s.statistic for s in st[2:5]] == [0.0, 0.0, 0.0]
    assert st[6].statistic == pytest.approx(0.0) and st[9].statistic == pytest.approx(2.0)
    assert st[9].threshold == 1.0 and "actuator current fault detected" in st[9].message
    assert st[9].bound == pytest.approx(1.0)          # b + C, with b = 0 (tau 0: never moves)


def test_load_baseline_follows_slow_drift_and_holds_the_baseline_while_in_alarm():
    # tau = 0.1 s at T = 0.01 s: the baseline moves 10 % of the difference per sample, so a
    # slow drift of 0.05 A/sample stays within C; a step of 3 A raises the alarm and, the
    # baseline being frozen while it is raised, it is still raised 30 samples later
    r = _load_baseline(tau=0.1)
    drift = [0.05 * k for k in range(40)]
    st = _feed(r, drift)
    assert not any(s.active for s in st) and max(s.statistic for s in st) < 1.0
    st = _feed(r, drift + [drift[-1] + 3.0] * 30)
    assert st[41].active and st[-1].active and st[-1].statistic == pytest.approx(3.0, abs=0.5)


def test_load_baseline_with_negative_direction_mirrors_the_signs():
    r = _load_baseline(direction=-1)
    st = _feed(r, [0, 0, 5, 5, 0, 0, -2, -2, -2])   # a load of the other sign, then a −2 fault
    assert [s.active for s in st] == [False] * 7 + [True, True]


def test_cusum_accumulates_small_persistent_shift():
    r = FaultRule.from_dict("position_sensor", {"rule": "cusum", "k": 0.5, "h": 3.0, "warmup": 0.0})
    st = _feed(r, [0, 0] + [1.0] * 10)
    first = next(i for i, s in enumerate(st) if s.active)
    assert first == 2 + 6  # 0.5 per sample above the drift: 3.0 reached after 6 samples, exceeded at 7th


def test_one_sided_cusum_ignores_the_other_sign():
    up = FaultRule.from_dict("actuator_current", {"rule": "cusum", "k": 0.5, "h": 3.0,
                                                  "direction": 1, "warmup": 0.0})
    both = FaultRule.from_dict("actuator_current", {"rule": "cusum", "k": 0.5, "h": 3.0, "warmup": 0.0})
    neg = [0, 0] + [-2.0] * 10
    assert not any(s.active for s in _feed(up, neg))           # a negative shift never accumulates
    assert any(s.active for s in _feed(both, neg))             # the two-sided test alarms on it
    assert max(s.statistic for s in _feed(up, neg)) == 0.0
    pos = [0, 0] + [2.0] * 10                                   # +1.5 per sample: 3 exceeded at the 3rd
    assert [s.active for s in _feed(up, pos)].index(True) == 2 + 2


def test_command_gate_blocks_starts_after_a_jump_of_the_watched_estimate():
    """A jump of n_f (a reference step) larger than step_gate blocks alarm starts for
    step_hold samples; small changes and a missing n_f do not; an alarm already raised stays."""
    r = FaultRule.from_dict("actuator_current", {"C": 1.0, "warmup": 0.0, "step_gate_param": "n_f",
                                                 "step_gate": 20.0, "step_hold": 3})
    det = Detector([r])
    n_f = [0, 0, 100, 100, 100, 100, 100, 105, 105]
    f_a = [0, 0, 5, 5, 5, 5, 5, 5, 5]
    st = [det.step(0.01 * k, {"f_a": (f_a[k], 1.0), "n_f": (n_f[k], 1.0)})[0] for k in range(9)]
    assert [s.gated for s in st] == [False, False, True, True, True, False, False, False, False]
    assert [s.active for s in st] == [False] * 5 + [True] * 4       # +5 Δn_f: no new block
    det2 = Detector([r])                                             # without n_f: no gate
    st2 = [det2.step(0.01 * k, {"f_a": (f_a[k], 1.0)})[0] for k in range(9)]
    assert [s.active for s in st2] == [False, False] + [True] * 7
    det3 = Detector([r])                                             # raised before the jump
    f_a3 = [5] * 9
    st3 = [det3.step(0.01 * k, {"f_a": (f_a3[k], 1.0), "n_f": (n_f[k], 1.0)})[0] for k in range(9)]
    assert all(s.active for s in st3)
    with pytest.raises(DetectorConfigError, match="step_gate_param"):
        FaultRule.from_dict("actuator_current", {"C": 1.0, "step_gate": 20.0})


def test_warmup_suppresses_startup_alarms():
    r = FaultRule.from_dict("actuator_current", {"C": 1.0, "warmup": 0.05})
    st = _feed(r, [5] * 10)
    assert [s.active for s in st].index(True) == 5


def test_invalid_estimate_gives_error_status_not_crash():
    r = FaultRule.from_dict("actuator_current", {"C": 1.0})
    st = _feed(r, [math.nan], sigmas=[1.0])
    assert st[0].level == 2 and "no valid estimate" in st[0].message


@pytest.mark.parametrize("params,needle", [
    ({"faults": ["actuator_current"]}, "actuator_current: settings missing"),
    ({"faults": ["actuator_current"], "actuator_current.rule": "threshold"}, "actuator_current.C"),
    ({"faults": ["actuator_current"], "actuator_current.C": -1}, "actuator_current.C"),
    ({"faults": ["actuator_current"], "actuator_current.C": 2, "actuator_current.rule": "magic"}, "rule"),
    ({"faults": ["actuator_current"], "actuator_current.C": 2, "actuator_current.colour": 1}, "unknown"),
    ({"faults": "actuator_current"}, "faults:"),
    ({"faults": ["actuator_current"], "actuator_current.rule": "load_baseline",
      "actuator_current.C": 1.0}, "actuator_current.direction"),
    ({"faults": ["actuator_current"], "actuator_current.rule": "load_baseline", "actuator_current.C": 1.0,
      "actuator_current.direction": 1, "actuator_current.load_margin": -1}, "actuator_current.load_margin"),
    ({"faults": ["actuator_current"], "actuator_current.rule": "load_baseline", "actuator_current.C": 1.0,
      "actuator_current.direction": 1, "actuator_current.load_clear": 1.5}, "actuator_current.load_clear"),
])
def test_detector_config_errors(params, needle):
    with pytest.raises(DetectorConfigError, match=needle):
        rules_from_params(params)


def test_score_known_intervals_delays_false_alarms_and_isolation():
    t = np.arange(20) * 0.1
    a_cur = np.zeros(20, bool); a_cur[[3, 4, 15, 16, 17]] = True
    a_sen = np.zeros(20, bool); a_sen[[16]] = True
    rr = RunResult(t=t, names=(), z=None, sigma=None, nis=None, stat={}, threshold={},
                   active={"actuator_current": a_cur, "position_sensor": a_sen}, level={},
                   rejected=np.zeros(20, bool))
    sc = score(rr, {"actuator_current": (1.4, 1.9), "position_sensor": None}, grace=0.0)
    c = sc["actuator_current"]
    assert c["alarms"] == [[0.3, 0.4], [1.5, 1.7]]
    assert c["first_detection"] == pytest.approx(1.5) and c["delay"] == pytest.approx(0.1)
    assert c["false_alarm_samples"] == 2 and c["wrong_isolation_samples"] == 0
    s = sc["position_sensor"]
    assert not s["present"] and s["false_alarm_samples"] == 1 and s["wrong_isolation_samples"] == 1
    assert intervals(t, np.ones(20, bool)) == [[0.0, 1.9]]


# --- bad input through the bag interface ------------------------------------------------

def _tiny_sim():
    from fdi_ros.sim.actuator_sim import simulate
    from fdi_ros.sim.scenario import Scenario
    return simulate(Scenario(model="linear", duration=0.2))


def test_bag_missing_topic_is_a_clear_error(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    p = tmp_path / "only_cmd"
    with Writer(p, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        w.add_connection("/actuator/speed_command", "sensor_msgs/msg/JointState", typestore=ts)
    with pytest.raises(BagError, match="no /actuator/joint_states topic"):
        read_actuator_bag(p)


def test_missing_and_corrupt_bags(tmp_path):
    with pytest.raises(BagError, match="does not exist"):
        read_actuator_bag(tmp_path / "nope")
    p = write_sim_bag(tmp_path / "b", _tiny_sim())
    mcap = next(p.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError):
        read_actuator_bag(p)


def test_nan_and_wrong_size_samples_are_flagged_and_rejected(tmp_path):
    from fdi_ros.evaluation.runner import run
    from fdi_ros.tools.common import load_estimator, load_rules
    sim = _tiny_sim()
    sim.n_m_meas[5] = np.nan
    p = write_sim_bag(tmp_path / "nan", sim)
    d = read_actuator_bag(p)
    assert d.flagged[5] and d.flagged.sum() == 1
    rr = run(d, load_estimator("ekf_l"), load_rules("detector_ekf_nl"))
    assert rr.rejected[5] and rr.rejected.sum() == 1
    assert np.all(np.isfinite(rr.z[6:]))
    # wrong array size in a message: the reader flags it
    from fdi_ros.bagio import actuator_bag as ab

    class Msg:
        name = ["motor", "servo"]
        velocity = np.array([1.0])
        position = np.array([np.nan, 0.1])
    assert all(math.isnan(v) for v in ab._measurement(Msg()))


def test_calibrate_drops_a_command_gate_the_estimator_cannot_feed():
    """EKF-L has no n_f: calibrating a template with the n_f command gate removes the gate
    (and says so) instead of shipping a gate that silently never acts."""
    from fdi_ros.detection.calibrate import calibrate
    from fdi_ros.sim.actuator_sim import simulate
    from fdi_ros.sim.scenario import data_set
    from fdi_ros.tools.common import load_estimator
    gate = {"C": 1.0, "direction": 1, "step_gate_param": "n_f", "step_gate": 20.0, "step_hold": 8}
    rules = [FaultRule.from_dict("actuator_current", gate)]
    data = [simulate(data_set(1, seed=1000).fault_free())]
    cal_l, info_l = calibrate(load_estimator("ekf_l"), rules, data)
    assert cal_l[0].step_gate == 0.0 and "n_f" in info_l["notes"][0]
    cal_nl, info_nl = calibrate(load_estimator("ekf_nl"), rules, data)
    assert cal_nl[0].step_gate == 20.0 and cal_nl[0].step_hold == 8 and not info_nl["notes"]


def test_calibrated_yaml_round_trips_the_load_baseline_rule():
    """What ``fdi calibrate`` writes for a load_baseline rule loads back to the same rule."""
    import yaml
    from fdi_ros.detection.calibrate import detector_yaml
    r = _load_baseline(C=0.93, tau=0.2, load_margin=1.5, load_clear=0.4, nis_gate=20.0, hold=3,
                       step_gate_param="n_f", step_gate=20.0, step_hold=5)
    params = yaml.safe_load(detector_yaml([r]))["/**/detector"]["ros__parameters"]
    (back,) = rules_from_params(params)
    assert back == r


def test_every_rule_has_its_statistic():
    from fdi_ros.detection.detector import RULES, STATISTICS
    assert set(RULES) == set(STATISTICS)
