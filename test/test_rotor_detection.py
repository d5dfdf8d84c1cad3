"""Rotor fault detection offline: the joint rules (vector, nis, inhibit), the calibration and
the shipped rotor detector on the three rotor bags (unbalance change, bearing drop, healthy)."""
import math
from pathlib import Path

import numpy as np
import pytest

from fdi_ros.detection.detector import ERROR, OK, WARN, Detector, DetectorConfigError
from fdi_ros.detection.joint import CompositeDetector, detector_from_dict, rules_from_params

ROOT = Path(__file__).resolve().parents[1]


def _params(**over):
    d = {"faults": ["unbalance", "bearing"],
         "unbalance": {"rule": "vector", "param": ["a", "b"], "C": 5.0, "warmup": 0.0},
         "bearing": {"rule": "nis", "C": 1.0, "window": 3, "on_count": 2, "warmup": 0.0,
                     "inhibit": ["unbalance"]}}
    for k, v in over.items():
        d[k] = dict(d[k], **v)
    return d


def test_vector_rule_is_the_norm_of_the_normalised_components():
    det = detector_from_dict(_params())
    assert isinstance(det, CompositeDetector)
    s = det.step(0.0, {"a": (3.0, 1.0), "b": (8.0, 2.0)}, 0.0)[0]   # z = (3, 4)
    assert s.statistic == pytest.approx(5.0) and s.level == WARN and not s.active
    assert s.estimate == pytest.approx(math.hypot(3, 8)) and s.sigma == pytest.approx(math.sqrt(2.5))
    s = det.step(0.1, {"a": (3.0, 1.0), "b": (8.2, 2.0)}, 0.0)[0]
    assert s.active and s.level == ERROR and s.param == "a,b"
    s = det.step(0.2, {"a": (3.0, 1.0)}, 0.0)[0]                     # b missing
    assert s.level == ERROR and "no valid estimate" in s.message


def test_nis_rule_window_persistence_and_inhibit():
    det = detector_from_dict(_params())
    quiet = {"a": (0.0, 1.0), "b": (0.0, 1.0)}
    lv = [det.step(k * 0.1, quiet, 2.0)[1] for k in range(4)]
    # window 3 must be full before a decision; then 2 samples over C = 1 raise the alarm
    assert [s.active for s in lv] == [False, False, False, True]
    assert lv[2].statistic == pytest.approx(2.0)
    # an unbalance alarm (or WARN) blocks a new bearing alarm: attributed, WARN, gated
    det.reset()
    big = {"a": (4.5, 1.0), "b": (0.0, 1.0)}                          # 4.5 > 0.8·5: WARN
    out = [det.step(k * 0.1, big, 2.0) for k in range(6)]
    assert all(o[0].level == WARN for o in out)
    assert not any(o[1].active for o in out) and out[-1][1].gated and out[-1][1].level == WARN
    assert "attributed to unbalance" in out[-1][1].message
    # the same NIS without the unbalance alarms
    det.reset()
    out = [det.step(k * 0.1, quiet, 2.0) for k in range(6)]
    assert out[-1][1].active and out[-1][0].level == OK


def test_joint_rule_errors():
    with pytest.raises(DetectorConfigError, match="unbalance.param"):
        rules_from_params(_params(unbalance={"param": ["a"]}))
    with pytest.raises(DetectorConfigError, match="bearing.C"):
        p = _params(); del p["bearing"]["C"]; rules_from_params(p)
    with pytest.raises(DetectorConfigError, match="must be a fault listed before"):
        p = _params(); p["faults"] = ["bearing", "unbalance"]; detector_from_dict(p)
    with pytest.raises(DetectorConfigError, match="unknown setting"):
        rules_from_params(_params(bearing={"k": 1.0}))


def test_plain_configurations_still_build_the_seed_detector():
    from fdi_ros.paramfile import load_params
    d = load_params(ROOT / "config/detector_ekf_nl.yaml", "detector")
    d.pop("hardware_id"); d.pop("stale_timeout", None)
    assert type(detector_from_dict(d)) is Detector


@pytest.fixture(scope="module")
def rotor_runs():
    from fdi_ros.bagio.rotor_bag import read_rotor_bag
    from fdi_ros.estimation.config import EKFConfig
    from fdi_ros.evaluation.rotor_detect import run_rotor
    from fdi_ros.paramfile import load_params
    cfg = EKFConfig.from_dict(load_params(ROOT / "config/rotor.yaml", "estimator"))
    dp = load_params(ROOT / "config/rotor_detector.yaml", "detector")
    assert dp.pop("hardware_id") == "rotor"
    dp.pop("stale_timeout", None)
    out = {}
    for b in ("rotor_measured", "rotor_unbalance_change", "rotor_bearing_drop"):
        path = ROOT / "bags" / b
        if not path.exists():
            pytest.skip(f"{b} missing (fdi rotor make-bags)")
        out[b] = run_rotor(read_rotor_bag(path), cfg, dp)
    return cfg, dp, out


def _first(rr, f):
    k = np.flatnonzero(rr.active[f])
    return rr.t[k[0]] if k.size else None


def test_shipped_rotor_detector_on_the_bags(rotor_runs):
    _, _, rr = rotor_runs
    h, u, b = rr["rotor_measured"], rr["rotor_unbalance_change"], rr["rotor_bearing_drop"]
    # healthy: no alarm, not even a WARN, on either fault
    assert all(h.level[f].max() == OK for f in ("unbalance", "bearing"))
    # unbalance change at 0.5 s: unbalance ERROR within 50 ms, then held; never a bearing alarm
    tu = _first(u, "unbalance")
    assert tu is not None and 0.5 <= tu < 0.55
    assert u.active["unbalance"][u.t >= tu].all() and not u.active["unbalance"][u.t < 0.5].any()
    assert not u.active["bearing"].any()
    # bearing drop at 0.5 s: bearing ERROR within 0.1 s, held; the unbalance stays OK
    tb = _first(b, "bearing")
    assert tb is not None and 0.5 <= tb < 0.6
    assert b.active["bearing"][b.t >= tb].all() and not b.active["bearing"][b.t < 0.5].any()
    assert b.level["unbalance"].max() == OK


def test_calibration_reproduces_the_shipped_thresholds(rotor_runs):
    from fdi_ros.bagio.rotor_bag import read_rotor_bag
    from fdi_ros.evaluation.rotor_detect import ROTOR_TEMPLATE, calibrate_rotor
    cfg, dp, _ = rotor_runs
    params, worst = calibrate_rotor(cfg, ROTOR_TEMPLATE, [read_rotor_bag(ROOT / "bags/rotor_measured")],
                                    margin=1.0)
    assert params["unbalance"]["C"] == 5.0 and worst["unbalance"][0] < 0.01     # the floor
    assert params["bearing"]["C"] == pytest.approx(2 * worst["bearing"][0])
    assert dp["bearing.C"] == pytest.approx(params["bearing"]["C"], rel=1e-3)
