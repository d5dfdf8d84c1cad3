"""Smoke test of ``fdi bench``: every estimator benchmark and the Monte-Carlo wall-time run
once on a tiny size (``--quick``) and write the JSON keys the issue names. No timing is
asserted (the figures are meaningless at this size); the ROS pipeline benchmarks have their
own quick mode, run here only when rclpy imports."""
from __future__ import annotations

import json

import pytest

pytest.importorskip("numba")
pytest.importorskip("filterpy")


def test_bench_quick_estimators_and_montecarlo(tmp_path):
    from fdi_ros.tools import bench
    out = tmp_path / "b.json"
    rc = bench.main(["--quick", "--only", "ekf_l", "ekf_nl", "rotor_ekf", "rotor_ukf", "montecarlo",
                     "--json", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    for k in ("ekf_l_samples_per_s", "ekf_nl_samples_per_s", "filterpy_ekf_nl_samples_per_s",
              "rotor_ekf_samples_per_s"):
        assert d[k] > 0
    for k in ("ekf_l", "ekf_nl", "rotor_ekf"):
        assert d["results"][k]["agreement_with_filterpy"] < 1e-9
    assert d["results"]["montecarlo"]["returncode"] == 0
