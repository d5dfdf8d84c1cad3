"""Episode scoring (fdi_ros.evaluation.episodes) on hand-made alarm sequences: detected and
missed episodes, delay, clear time (also with a flickering alarm, one that never clears and
one the run cuts short), false-alarm samples and episodes per hour, wrong isolation, causes,
totals over runs, and the legacy fields equal to runner.score for one episode per fault."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from fdi_ros.evaluation import episodes as E
from fdi_ros.evaluation.runner import score as runner_score

T = 0.01
t = np.round(np.arange(1000) * T, 10)     # 10 s


def alarm(*spans):
    """Alarm on for every sample with lo <= t <= hi for each (lo, hi)."""
    a = np.zeros(t.size, bool)
    for lo, hi in spans:
        a |= (t >= lo - 1e-9) & (t <= hi + 1e-9)
    return a


def ep(on, end, size=1.0, tags=()):
    return {"onset": on, "end": end, "size": size, "tags": list(tags)}


def test_detected_delay_and_clear_time():
    r = E.score_fault(t, alarm((2.05, 3.10)), [ep(2.0, 3.0)])
    e = r["episodes"][0]
    assert e["detected"] and e["first_alarm"] == pytest.approx(2.05)
    assert e["delay"] == pytest.approx(0.05)
    assert e["cleared"] is True and e["clear_time"] == pytest.approx(0.11)   # first off sample 3.11
    assert r["false_alarm_samples"] == 0 and r["n_false_alarm_episodes"] == 0
    # an alarm already on at the onset: delay 0
    r = E.score_fault(t, alarm((1.5, 2.5)), [ep(2.0, 3.0)], clear_grace=0.2)
    assert r["episodes"][0]["delay"] == pytest.approx(0.0)
    assert r["episodes"][0]["clear_time"] == pytest.approx(0.0)              # off at the end
    assert r["n_false_alarm_episodes"] == 1 and r["false_alarm_samples"] == 50  # 1.50..1.99


def test_missed_and_late_alarm():
    # the alarm comes after end + detect_grace: missed; inside end + clear_grace: not a false alarm
    r = E.score_fault(t, alarm((6.1, 6.15)), [ep(5.0, 6.0)], detect_grace=0.05, clear_grace=0.2)
    assert not r["episodes"][0]["detected"] and r["episodes"][0]["delay"] is None
    assert r["episodes"][0]["clear_time"] is None
    assert r["false_alarm_samples"] == 0
    # with a shorter clear grace the same samples are one false-alarm episode
    r = E.score_fault(t, alarm((6.1, 6.15)), [ep(5.0, 6.0)], clear_grace=0.05)
    assert r["n_false_alarm_episodes"] == 1 and r["false_alarm_samples"] == 6


def test_false_alarm_episodes_per_hour_and_fault_free_samples():
    act = alarm((1.0, 1.2), (7.0, 7.0), (8.0, 8.5))
    r = E.score_fault(t, act, [ep(4.0, 5.0)], clear_grace=0.2)
    assert r["n_false_alarm_episodes"] == 3
    assert [x["samples"] for x in r["false_alarm_episodes"]] == [21, 1, 51]
    assert r["false_alarm_samples"] == 73
    # window [4.0, 5.2] holds 121 samples
    assert r["fault_free_samples"] == 1000 - 121
    assert r["duration_s"] == pytest.approx(10.0)
    assert r["false_alarm_episodes_per_hour"] == pytest.approx(3 / (10.0 / 3600))
    # a run of alarm crossing the window's edge: only its part outside counts, as one episode
    r = E.score_fault(t, alarm((4.5, 5.5)), [ep(4.0, 5.0)], clear_grace=0.2)
    assert r["n_false_alarm_episodes"] == 1 and r["false_alarm_samples"] == 30   # 5.21..5.50
    assert r["episodes"][0]["cleared"] is True
    assert r["episodes"][0]["clear_time"] == pytest.approx(0.51)


def test_flickering_alarm_clears_only_when_it_stays_off():
    # off 3 samples (3.01-3.03), on again 3.04-3.20, then off for good
    act = alarm((2.1, 3.0), (3.04, 3.20))
    r = E.score_fault(t, act, [ep(2.0, 3.0)], settle=0.1)
    assert r["episodes"][0]["clear_time"] == pytest.approx(0.21)
    # with a settle of 0.02 s the first 3-sample gap counts as cleared
    r = E.score_fault(t, act, [ep(2.0, 3.0)], settle=0.02)
    assert r["episodes"][0]["clear_time"] == pytest.approx(0.01)


def test_not_cleared_and_cut_short():
    r = E.score_fault(t, alarm((2.1, 9.99)), [ep(2.0, 3.0)])
    assert r["episodes"][0]["cleared"] is False and r["episodes"][0]["clear_time"] is None
    # the alarm stays on into the next episode of the same fault: not cleared
    r = E.score_fault(t, alarm((2.1, 6.0)), [ep(2.0, 3.0), ep(5.0, 6.0)])
    assert r["episodes"][0]["cleared"] is False and r["episodes"][1]["detected"]
    # a fault that lasts to the end of the run cannot clear: unknown, not "not cleared"
    r = E.score_fault(t, alarm((9.5, 9.99)), [ep(9.4, 10.0)])
    assert r["episodes"][0]["detected"] and r["episodes"][0]["cleared"] is None
    s = E.summarize([{"f": r}])["f"]
    assert s["not_cleared"] == 0 and s["clear_max"] is None


def test_wrong_isolation_and_causes():
    cur = alarm((3.1, 3.3), (6.02, 6.4))
    episodes = {"actuator_current": [], "position_sensor": [ep(3.0, 3.5)],
                "load": [ep(5.0, 6.0, 70.0)]}
    r = E.score_run(t, {"actuator_current": cur, "position_sensor": np.zeros(t.size, bool)},
                    episodes, moves=[])
    c = r["actuator_current"]
    assert c["wrong_isolation_samples"] == 21
    assert [x["cause"] for x in c["false_alarm_episodes"]] == ["other_fault", "load_removal"]
    assert r["position_sensor"]["n_detected"] == 0
    r = E.score_fault(t, alarm((5.2, 5.3), (8.3, 8.4), (9.5, 9.6)), [], loads=[ep(5.0, 6.0)], moves=[8.0])
    assert [x["cause"] for x in r["false_alarm_episodes"]] == ["load_onset", "reference_move", "other"]


def test_summarize_totals():
    a = E.score_fault(t, alarm((2.03, 3.0), (8.0, 8.1)), [ep(2.0, 3.0), ep(5.0, 6.0)])
    b = E.score_fault(t, alarm((2.07, 3.05)), [ep(2.0, 3.0, tags=("load",))])
    s = E.summarize([{"f": a}, {"f": b}])["f"]
    assert (s["episodes"], s["detected"]) == (3, 2)
    assert s["detection_rate"] == pytest.approx(2 / 3)
    assert s["delay_median"] == pytest.approx(0.05)
    assert s["delay_max"] == pytest.approx(0.07)
    assert s["clear_max"] == pytest.approx(0.06)
    assert s["false_alarm_episodes"] == 1 and s["false_alarm_samples"] == 11
    assert s["hours"] == pytest.approx(20.0 / 3600)
    assert s["false_alarm_episodes_per_hour"] == pytest.approx(1 / (20.0 / 3600))
    assert s["false_alarm_fraction"] == pytest.approx(11 / s["fault_free_samples"])
    tagged = E.summarize([{"f": a}, {"f": b}], select=lambda e: "load" in e["tags"])["f"]
    assert (tagged["episodes"], tagged["detected"]) == (1, 1)
    text = E.format_summary(E.summarize([{"actuator_current": a}]))
    assert "episodes 1/2 detected (50.0 %)" in text and "per hour" in text


def test_legacy_score_equals_runner_score_for_one_episode():
    act = {"actuator_current": alarm((2.75, 2.99), (1.0, 1.1)), "position_sensor": alarm((0.77, 0.91))}
    windows = {"actuator_current": (2.7, 3.0), "position_sensor": (0.7, 0.9)}
    eps = {f: [ep(*w)] for f, w in windows.items()}
    rr = SimpleNamespace(t=t[:300], active={f: a[:300] for f, a in act.items()})
    want = runner_score(rr, windows, 0.05)
    got = E.legacy_score(t[:300], rr.active, eps, 0.05)
    assert got == want


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="shape"):
        E.score_fault(t, np.zeros(5, bool), [])
    with pytest.raises(ValueError, match="clear_grace"):
        E.score_fault(t, np.zeros(t.size, bool), [], clear_grace=-1)
    with pytest.raises(ValueError, match="settle"):
        E.score_fault(t, np.zeros(t.size, bool), [], settle=float("nan"))
