"""Smoke test of ``fdi bench`` (the thin entry point ``fdi_ros.tools.bench`` running
``bench/fdi_bench.py`` of the source tree): every estimator benchmark and the Monte-Carlo wall-time run
once on a tiny size (``--quick``) and write the JSON keys the issue names. No timing is
asserted (the figures are meaningless at this size); the ROS pipeline benchmarks (lossless
rate, latency, ten namespaced pairs, memory) run once in their quick mode when rclpy imports,
and only their output's structure and the sample counts are checked; so does the fleet
benchmark (N = 1 and 4 actuators, 200 samples each, beside the pair: lossless, every row's
CPU read). Without the bench directory the entry point says so in one line."""
from __future__ import annotations

import json

import pytest


def test_bench_entry_point_without_the_bench_directory(tmp_path, capsys, monkeypatch):
    from fdi_ros.tools import bench
    monkeypatch.setenv("FDI_BENCH_DIR", str(tmp_path / "no_bench_here"))
    assert bench.main(["--quick"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "not installed with the package" in err[0] and "bench/" in err[0]


def _need_extras():
    pytest.importorskip("numba")
    pytest.importorskip("filterpy")


def test_bench_quick_estimators_and_montecarlo(tmp_path):
    _need_extras()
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


def test_bench_quick_pipeline(tmp_path, ros_env):
    _need_extras()
    pytest.importorskip("rclpy")
    from fdi_ros.tools import bench
    out = tmp_path / "p.json"
    rc = bench.main(["--quick", "--only", "pipeline_rate", "pipeline_latency", "pipeline_multi",
                     "pipeline_memory", "--json", str(out)])
    assert rc == 0
    r = json.loads(out.read_text())["results"]
    assert r["pipeline_rate"]["rows"] and r["pipeline_latency"]["samples"] > 0
    m = r["pipeline_multi"]
    assert m["pairs"] == 10 and len(m["pairs_detail"]) == 10
    for p in m["pairs_detail"]:   # every pair diagnosed samples and its CPU was read
        assert p["diagnosed"] > 0 and p["estimator_cpu_percent"] > 0 and p["detector_cpu_percent"] > 0
    mem = r["pipeline_memory"]
    assert mem["samples_diagnosed"] > 0
    for k in ("replay", "estimator", "detector"):
        assert mem["nodes"][k]["rss_mb_start"] > 0 and mem["nodes"][k]["rss_mb_end"] > 0


def test_bench_quick_fleet(tmp_path, ros_env):
    pytest.importorskip("numba")
    pytest.importorskip("rclpy")
    from fdi_ros.tools import bench
    out = tmp_path / "f.json"
    rc = bench.main(["--quick", "--only", "fleet", "--json", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    rows = d["results"]["fleet"]["rows"]
    assert [(r["kind"], r["N"]) for r in rows] == [("relay", 1), ("pair", 1), ("fleet", 1), ("fleet", 4)]
    for r in rows:
        assert r["lost"] == 0 and r["K"] == 200 and r["cpu_s"] > 0 and r["cpu_ms_per_actuator_sample"] > 0
    assert set(d["fleet_cpu_ms_per_actuator_sample"]) == {"1", "4"} and d["pair_cpu_ms_per_sample"] > 0
    assert d["relay_cpu_ms_per_sample"] > 0
