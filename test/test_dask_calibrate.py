"""Calibration and evaluation on a Dask cluster give the local results (tools.common.parallel_map).

A small in-process ``LocalCluster`` (no worker processes, two threads) stands in for a
fleet's cluster: ``fdi calibrate --bags … --scheduler ADDRESS`` must write the same
detector YAML as the local run, and ``calibrate_parallel`` the same thresholds and
effective sample counts as the serial one.
"""
from __future__ import annotations

import pytest

distributed = pytest.importorskip("distributed")

BAGS = ["bags/set3_nofault", "bags/set4_nofault", "bags/example_actuator/cal_set3_0",
        "bags/example_actuator/cal_set4_var1"]


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster
    c = LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None)
    yield c
    c.close()


def test_calibrate_parallel_same_on_dask(cluster):
    from distributed import Client

    from fdi_ros.bagio.actuator_bag import read_actuator_bag
    from fdi_ros.detection.calibrate import calibrate_parallel, rules_from_template
    from fdi_ros.paramfile import config_path, load_params
    from fdi_ros.tools.common import load_estimator
    cfg = load_estimator("ekf_nl")
    rules = rules_from_template(load_params(config_path("detector_rules"), "detector"))
    data = [read_actuator_bag(b) for b in BAGS]
    local, li = calibrate_parallel(cfg, rules, data, jobs=1)
    with Client(cluster) as client:
        remote, ri = calibrate_parallel(cfg, rules, data, scheduler=client)
    assert [r.C for r in local] == [r.C for r in remote]
    assert li["n_eff"] == ri["n_eff"] and li["worst_run"] == ri["worst_run"]
    assert li["samples"] == ri["samples"] > 0


def test_cli_scheduler_address_writes_same_yaml(cluster, tmp_path, capsys):
    from fdi_ros.tools.calibrate import main
    a, b = tmp_path / "local.yaml", tmp_path / "dask.yaml"
    assert main(["--bags", *BAGS, "--out", str(a), "--jobs", "1"]) == 0
    assert main(["--bags", *BAGS, "--out", str(b), "--scheduler", cluster.scheduler_address]) == 0
    assert a.read_text() == b.read_text()
    out = capsys.readouterr()
    assert "effective" in out.out + out.err


def test_bad_scheduler_is_one_line(tmp_path, capsys):
    from fdi_ros.tools.calibrate import main
    rc = main(["--bags", BAGS[0], "--out", str(tmp_path / "x.yaml"),
               "--scheduler", "tcp://127.0.0.1:9"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("fdi calibrate: error:") and "Dask scheduler" in err[-1]


def test_eval_bags_same_on_dask(cluster, tmp_path):
    import json

    from fdi_ros.tools.eval import main
    bags = ["bags/set3", "bags/set4", "bags/example_actuator/fault_set3",
            "bags/example_actuator/fault_set4"]
    a, b = tmp_path / "local.json", tmp_path / "dask.json"
    assert main([*bags, "--json", str(a), "--jobs", "1"]) == 0
    assert main([*bags, "--json", str(b), "--scheduler", cluster.scheduler_address]) == 0
    ja, jb = json.loads(a.read_text()), json.loads(b.read_text())
    assert ja == jb and set(ja["bags"]) == set(bags)
