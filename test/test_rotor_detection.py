"""Rotor fault detection offline: the joint rules (vector, nis, inhibit), the calibration and
the shipped rotor detector on the three rotor bags (unbalance change, bearing drop, healthy),
noise-free and with 10 nm / 100 nm probe noise (fixed seeds)."""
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
    # bearing drop at 0.5 s: bearing ERROR within 0.25 s (0.614 s measured), held; the
    # unbalance stays OK
    tb = _first(b, "bearing")
    assert tb is not None and 0.5 <= tb < 0.75
    assert b.active["bearing"][b.t >= tb].all() and not b.active["bearing"][b.t < 0.5].any()
    assert b.level["unbalance"].max() == OK


def test_calibration_reproduces_the_shipped_thresholds(rotor_runs):
    """The shipped C: the fault-free bag noise-free and with 100 nm noise, seeds 1000-1004
    (the YAML header names the seeds that set the maxima); re-run here on the
    noise-free bag and the seed that set the bearing maximum."""
    import re

    from fdi_ros.bagio.rotor_bag import read_rotor_bag
    from fdi_ros.evaluation.rotor_detect import (CALIBRATION_NOISE, CALIBRATION_SEEDS,
                                                 ROTOR_TEMPLATE, calibrate_rotor, with_noise)
    cfg, dp, _ = rotor_runs
    head = (ROOT / "config/rotor_detector.yaml").read_text()
    m = re.search(r"max alarmable statistic: \{'unbalance': ([0-9.e+-]+), 'bearing': ([0-9.e+-]+)\}", head)
    assert m and "seeds [1000, 1001, 1002, 1003, 1004]" in head and 1003 in CALIBRATION_SEEDS
    clean = read_rotor_bag(ROOT / "bags/rotor_measured")
    params, worst = calibrate_rotor(cfg, ROTOR_TEMPLATE, [clean, with_noise(clean, CALIBRATION_NOISE, 1003)],
                                    margin=1.0)
    assert worst["bearing"][0] == pytest.approx(float(m.group(2)), rel=1e-3)
    assert worst["unbalance"][0] <= float(m.group(1)) * (1 + 1e-3)
    for f in ("unbalance", "bearing"):     # max x 2 is below the vector rule's floor C = 5
        assert params[f]["C"] == 5.0 == dp[f"{f}.C"]


@pytest.mark.parametrize("noise", [1e-8, 1e-7])
def test_bearing_and_unbalance_detection_with_probe_noise(rotor_runs, noise):
    """10 nm and 100 nm probe noise (test seed 0; calibration used 1000-1004): no alarm on
    the healthy bag, the unbalance change is an unbalance ERROR (never a bearing one), the
    bearing drop a bearing ERROR (measured 0.632 s at 10 nm, 0.732 s at 100 nm) with the
    unbalance OK."""
    from fdi_ros.bagio.rotor_bag import read_rotor_bag
    from fdi_ros.evaluation.rotor_detect import run_rotor, with_noise
    cfg, dp, _ = rotor_runs
    rr = {b: run_rotor(with_noise(read_rotor_bag(ROOT / "bags" / b), noise, 0), cfg, dp)
          for b in ("rotor_measured", "rotor_unbalance_change", "rotor_bearing_drop")}
    h, u, b = rr["rotor_measured"], rr["rotor_unbalance_change"], rr["rotor_bearing_drop"]
    assert not h.active["unbalance"].any() and not h.active["bearing"].any()
    tu = _first(u, "unbalance")
    assert tu is not None and 0.5 <= tu < 0.55 and not u.active["unbalance"][u.t < 0.5].any()
    assert not u.active["bearing"].any()
    tb = _first(b, "bearing")
    assert tb is not None and 0.5 <= tb < 0.9 and b.active["bearing"][b.t >= tb].all()
    assert not b.active["unbalance"].any()
