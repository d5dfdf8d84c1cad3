"""The parameter schema (fdi_ros.params): the generated docs tables are current, the core
validation is driven by it (known keys, ranges, messages naming the parameter and why) and
the shipped configurations pass it unchanged."""
from __future__ import annotations

from pathlib import Path

import pytest

from fdi_ros import params
from fdi_ros.detection.detector import DetectorConfigError, FaultRule
from fdi_ros.estimation.config import ConfigError, EKFConfig
from fdi_ros.paramfile import config_path, load_params

DOCS = Path(__file__).resolve().parent.parent / "docs" / "NODES.md"


def test_docs_tables_are_generated_from_the_schema():
    text = DOCS.read_text()
    assert params.render_docs(text) == text, \
        "docs/NODES.md parameter tables are stale: python -m fdi_ros.params --write docs/NODES.md"
    for key in params.DOC_TABLES:
        assert f"<!-- params:{key} -->" in text, key
    # and the check notices a stale table
    assert params.render_docs(text.replace("| `rate` | float | 1.0 |", "| `rate` | float | 2.0 |")) == text


def test_known_keys_are_the_schema():
    assert params.names(params.ESTIMATOR) == set(EKFConfig.__dataclass_fields__)
    assert params.names(params.FAULT_RULE) == set(FaultRule.__dataclass_fields__) - {"fault"}
    from fdi_ros.models.actuator import ActuatorParams
    assert params.names(params.PLANT_ACTUATOR) == set(ActuatorParams.__dataclass_fields__)


def _est(**kw):
    d = load_params(config_path("ekf_nl"), "estimator")
    d.update(kw)
    return d


@pytest.mark.parametrize("key, value, needle", [
    ("plant.alpha", 0.0, "plant.alpha: must be > 0, got 0.0"),
    ("plant.alpha", -1.0, "plant.alpha: must be > 0, got -1.0"),
    ("plant.Jm", float("nan"), "plant.Jm: must be > 0"),
    ("plant.antiwindup", 2.0, "plant.antiwindup: must be a number >= 0 and <= 1"),
    ("substeps", 0, "substeps: must be an integer >= 1, got 0"),
    ("substeps", True, "substeps: must be an integer >= 1, got True"),
    ("sample_time", -0.01, "sample_time: must be a positive number"),
    ("integrator", "rk45", "integrator: must be one of 'rk4', 'euler'"),
    ("max_gap", float("inf"), "max_gap: must be a number of seconds >= 0"),
    ("load_compensation", 1.5, "load_compensation: must be a rate in [0, 1]"),
    ("guard_window", 2.5, "guard_window: must be an integer >= 1"),
    ("bogus", 1, "unknown estimator parameter(s) ['bogus']"),
])
def test_estimator_errors_name_the_parameter(key, value, needle):
    with pytest.raises(ConfigError) as e:
        EKFConfig.from_dict(_est(**{key: value}))
    assert needle in str(e.value), str(e.value)


@pytest.mark.parametrize("key, value, needle", [
    ("C", -1.0, "actuator_current.C: must be a number >= 0, got -1.0"),
    ("on_count", 0, "actuator_current.on_count: must be an integer >= 1, got 0"),
    ("direction", 2, "actuator_current.direction: must be one of -1, 0, 1, got 2"),
    ("load_clear", 1.5, "actuator_current.load_clear: must be a fraction of load_margin in [0, 1]"),
    ("warmup", "x", "actuator_current.warmup: must be a number >= 0"),
    ("zzz", 1, "actuator_current: unknown setting(s) ['zzz']"),
])
def test_detector_errors_name_the_setting(key, value, needle):
    d = {"param": "f_a", "rule": "threshold", "C": 1.0, key: value}
    with pytest.raises(DetectorConfigError) as e:
        FaultRule.from_dict("actuator_current", d)
    assert needle in str(e.value), str(e.value)


def test_shipped_configs_pass_and_keep_their_values():
    from fdi_ros.detection.joint import detector_from_dict

    for name in ("ekf_nl", "ekf_l", "ekf_nl_seed", "ekf_l_seed", "rotor"):
        c = EKFConfig.from_dict(load_params(config_path(name), "estimator"))
        assert c.substeps >= 1 and c.sample_time > 0
    for name in ("detector_ekf_nl", "detector_ekf_l", "detector_ekf_nl_seed", "detector_ekf_l_seed",
                 "rotor_detector"):
        d = load_params(config_path(name), "detector")
        det = detector_from_dict(d)
        for r in det.rules:
            if f"{r.fault}.C" in d:
                assert r.C == d[f"{r.fault}.C"]


def test_descriptor_of_a_schema_entry():
    pytest.importorskip("rclpy")
    from fdi_ros.nodes._common import descriptor

    spec = params.by_name(params.DETECTOR_NODE)["qos_depth"]
    d = descriptor(spec)
    assert d.read_only and d.integer_range[0].from_value == 1 and "default 1000" in d.description
    spec = params.by_name(params.FAULT_RULE)["load_clear"]
    d = descriptor(spec)
    assert not d.read_only and d.floating_point_range[0].from_value == 0.0
    assert d.floating_point_range[0].to_value == 1.0
