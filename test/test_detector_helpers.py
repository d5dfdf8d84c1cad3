"""The detector node's helper modules on their own: the timeline/foreign-publisher rule
(``detector_input``), the live parameter rule (``detector_params``) and the status fields
(``detector_status``), without a ROS graph."""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

pytest.importorskip("rclpy")

from fdi_ros.nodes import detector_input as di  # noqa: E402
from fdi_ros.nodes import detector_params as dp  # noqa: E402
from fdi_ros.nodes import detector_status as ds  # noqa: E402

CFG = {"faults": ["actuator_current", "position_sensor"],
       "actuator_current.param": "f_a", "actuator_current.rule": "threshold",
       "actuator_current.C": 3.0, "actuator_current.warmup": 0.0,
       "position_sensor.param": "f_s", "position_sensor.rule": "threshold",
       "position_sensor.C": 3.0, "position_sensor.warmup": 0.0}


def prm(name, value):
    return SimpleNamespace(name=name, value=value)


def test_reset_reason_and_follows():
    assert di.reset_reason(10, True, 5, 5, 9) == "filter restarted (reset flag)"
    assert di.reset_reason(10, False, 6, 5, 9) == "new filter run (epoch)"
    assert di.reset_reason(8, False, 5, 5, 9) == "stamp went back"
    assert di.reset_reason(10, False, 5, 5, 9) == "" and di.reset_reason(10, False, 5, 5, None) == ""
    # the followed publisher's next sequence number, or the handoff: followed
    assert di.follows("dds", 8, "dds", 7, 100.0, 100.0)
    assert di.follows("local", None, "local", None, 100.0, 100.0)
    # another publisher while the followed one is live: not followed; once it is silent: followed
    assert not di.follows("dds", 3, "dds", 7, 100.0, 100.0 + di.FOREIGN_SILENCE / 2)
    assert not di.follows("dds", 8, "local", None, 100.0, 100.0)
    assert di.follows("dds", 3, "dds", 7, 100.0, 100.0 + di.FOREIGN_SILENCE)
    assert di.pub_seq({"publication_sequence_number": 12}) == 12
    assert di.pub_seq(None) is None and di.pub_seq({}) is None
    assert di.pub_seq(SimpleNamespace(publication_sequence_number=4)) == 4


def test_live_change_keeps_state_and_refuses_with_reason():
    from fdi_ros.detection.joint import detector_from_dict

    det = detector_from_dict(CFG)
    for k in range(5):
        det.step(0.01 * k, {"f_a": (10.0, 1.0), "f_s": (0.0, 1.0)}, 1.0)
    new, cfg, node, rule = dp.live_change(det, dict(CFG), [prm("actuator_current.C", 4.0),
                                                           prm("stale_timeout", 2.0)])
    assert cfg["actuator_current.C"] == 4.0 and node == {"stale_timeout": 2.0}
    assert rule == {"actuator_current.C": 4.0} and new._st is det._st   # decision state kept
    with pytest.raises(dp.ChangeRefused, match="actuator_current"):
        dp.live_change(det, dict(CFG), [prm("actuator_current.C", -1.0)])
    with pytest.raises(dp.ChangeRefused, match="status_topic: applies at start-up only"):
        dp.live_change(det, dict(CFG), [prm("status_topic", "x")])
    with pytest.raises(dp.ChangeRefused, match="stale_period"):
        dp.live_change(det, dict(CFG), [prm("stale_period", "soon")])
    assert dp.live_change(det, dict(CFG), [prm("use_sim_time", True)])[0] is None


def test_status_fields_threshold_on_the_estimate_scale():
    from fdi_ros.detection.joint import detector_from_dict

    det = detector_from_dict(CFG)
    out = det.step(0.5, {"f_a": (10.0, 2.0), "f_s": (0.0, 1.0)}, 1.0)
    node = SimpleNamespace(rules=ds.index_rules(det), prefix="ns/detector", epoch_ns=2 * 10**9,
                           p={"hardware_id": "hw"})
    s = next(s for s in out if s.fault == "actuator_current")
    lv, name, msg, hw, pairs = ds.status_fields(node, s)
    v = dict(pairs)
    assert (name, hw, lv) == ("ns/detector: actuator current", "hw", s.level)
    assert v["threshold"] == pytest.approx(s.threshold * s.sigma) and v["rule"] == "threshold"
    assert s.level == 2 and s.onset == 0.5 and v["onset"] == 2.5   # onset on the stamp scale
    assert v["threshold"] == pytest.approx(6.0) and v["estimate"] == 10.0
    assert ds.to_tuple((lv, name, msg, hw, pairs))[4][0][0] == "estimate"
    assert ds.stale_text(3.04, 5) == "no estimate received for 3.0 s"
    assert ds.stale_text(math.inf, 0) == "no estimate received yet"
