"""Rotor estimation: EKF discrete hook vs the generic path, correction, augmented EKF, UKF, bags."""
import json

import numpy as np
import pytest

from fdi_ros.estimation.ekf import ParameterEKF
from fdi_ros.estimation.ukf import UnscentedEstimator
from fdi_ros.evaluation.rotor_study import convergence, filter_config, node_rms, run_filter
from fdi_ros.models.rotor import MEASURED_SETS, RotorParams, build_from_dict, rotor_input
from fdi_ros.sim.rotor_sim import RotorScenario, simulate

ME = RotorParams().me


@pytest.fixture(scope="module")
def short_truth():
    return simulate(RotorScenario("measured", duration=0.1))


class _NoHook:
    """The rotor model without its discretisation hook (forces the EKF's generic path)."""

    def __init__(self, m):
        self._m = m

    def __getattr__(self, k):
        if k == "discretize":
            raise AttributeError(k)
        return getattr(self._m, k)


def test_discrete_hook_matches_generic_ekf_path(short_truth):
    cfg = filter_config("eq23", MEASURED_SETS[4], reduction="guyan", augmented=True, s_a=1e-4)
    cfg.q_discretization = "van_loan"
    cfg.substeps = 50
    a = ParameterEKF(cfg)
    a.model.forcing = "zoh"          # the generic path holds u over the step, like ZOH
    b = ParameterEKF(cfg, model=_NoHook(build_from_dict(cfg.plant)))
    Y = short_truth.measure(a.model.output_names)
    for k in range(30):
        ra = a.step(short_truth.t[k], Y[k], short_truth.u[k])
        rb = b.step(short_truth.t[k], Y[k], short_truth.u[k])
    np.testing.assert_allclose(ra.z, rb.z, rtol=1e-4, atol=1e-6 * np.abs(rb.z).max())
    np.testing.assert_allclose(a.P, b.P, rtol=1e-3, atol=1e-6 * np.abs(b.P).max())


def test_eq23_ekf_corrects_unmeasured_disks_with_4_dofs(short_truth):
    bad = simulate(RotorScenario("modelled", duration=0.1, unbalance_fraction=0.2, x0_disp=1e-6))
    e0 = node_rms(bad.x, bad.dof_names, short_truth, ("n4", "n8"), t0=0.05)
    out = run_filter(filter_config("eq23", MEASURED_SETS[4], reduction="guyan"), short_truth)
    e1 = node_rms(out["z"][:, :out["nx"]], out["model"].state_names, short_truth, ("n4", "n8"), t0=0.05)
    for nd in ("n4", "n8"):
        assert e1[nd] < 0.05 * e0[nd]


def test_augmented_ekf_converges_to_unbalance(short_truth):
    cfg = filter_config("eq23", MEASURED_SETS[4], reduction="guyan", augmented=True, s_a=1e-4)
    assert np.allclose(cfg.theta0, [0.2 * ME, 0.0])
    out = run_filter(cfg, short_truth)
    th = out["z"][:, -2:]
    tc = convergence(th, short_truth.theta, short_truth.t)
    assert tc is not None and tc < 0.05
    assert abs(np.hypot(*th[-1]) / ME - 1) < 0.01
    assert out["sigma"][-1, -2:].max() < 0.1 * ME
    # the thesis covariances (Q = 0.1 I) leave θ at its 20 % start
    out_t = run_filter(filter_config("thesis", MEASURED_SETS[4], reduction="guyan", augmented=True), short_truth)
    assert convergence(out_t["z"][:, -2:], short_truth.theta, short_truth.t) is None


def test_ukf_equals_ekf_on_the_linear_rotor(short_truth):
    cfg = filter_config("eq23", MEASURED_SETS[2], reduction="guyan", augmented=True, s_a=1e-3)
    e, u = ParameterEKF(cfg), UnscentedEstimator(cfg)
    Y = short_truth.measure(e.model.output_names)
    for k in range(150):
        re = e.step(short_truth.t[k], Y[k], short_truth.u[k])
        ru = u.step(short_truth.t[k], Y[k], short_truth.u[k])
    np.testing.assert_allclose(ru.z, re.z, rtol=1e-7, atol=1e-9 * np.abs(re.z).max())
    np.testing.assert_allclose(ru.sigma, re.sigma, rtol=1e-6)
    assert ru.nis == pytest.approx(re.nis, rel=1e-5, abs=1e-12)
    assert ru.names == re.names


def test_convergence_metric():
    t = np.linspace(0, 1, 11)
    tru = np.tile([1.0, 0.0], (11, 1))
    est = tru.copy(); est[:4] = [0.5, 0.0]; est[6] = [np.cos(0.2), np.sin(0.2)]   # 11.5° at t=0.6
    assert convergence(est, tru, t) == pytest.approx(0.7)
    assert convergence(tru, tru, t) == 0.0
    est[-1] = [2.0, 0.0]
    assert convergence(est, tru, t) is None


def test_rotor_bag_round_trip_and_input(tmp_path):
    from fdi_ros.bagio.rotor_bag import read_rotor_bag, write_rotor_bag
    sim = simulate(RotorScenario("unbalance_change", duration=0.02, event_time=0.01, theta_after=(ME, ME)))
    write_rotor_bag(tmp_path / "b", sim, MEASURED_SETS[4], decimate=2)
    d = read_rotor_bag(tmp_path / "b")
    assert d.names == MEASURED_SETS[4] and d.y.shape == (101, 4)
    np.testing.assert_array_equal(d.y, sim.measure(MEASURED_SETS[4])[::2])
    np.testing.assert_allclose(d.u, rotor_input(d.t), rtol=0, atol=1e-8 * np.abs(d.u).max())
    assert d.truth["theta_s"][0] == 0.0 and d.truth["theta_s"][-1] == pytest.approx(ME)
    assert d.scenario["rate_hz"] == pytest.approx(5000.0)


def test_preset_detects_unbalance_change_in_shipped_bag():
    from pathlib import Path

    from fdi_ros.bagio.rotor_bag import read_rotor_bag
    from fdi_ros.detection.joint import detector_from_dict
    from fdi_ros.estimation.config import EKFConfig
    from fdi_ros.paramfile import load_params
    root = Path(__file__).resolve().parents[1]
    cfg = EKFConfig.from_dict(load_params(root / "config/rotor.yaml", "estimator"))
    dp = load_params(root / "config/rotor_detector.yaml", "detector")
    assert dp.pop("hardware_id") == "rotor"
    dp.pop("stale_timeout", None)
    d = read_rotor_bag(root / "bags/rotor_unbalance_change")
    ekf, det = ParameterEKF(cfg), detector_from_dict(dp)
    first = None
    for k in range(len(d.t)):
        r = ekf.step(d.t[k], d.y[k], d.u[k])
        st = det.step(d.t[k], {n: (r.value(n), r.std(n)) for n in cfg.estimate}, r.nis)
        assert not st[1].active, "the unbalance change must not be reported as a bearing fault"
        if st[0].active and first is None:
            first = d.t[k]
    assert first is not None and 0.5 <= first < 0.55


def test_cli_modes_json(capsys):
    from fdi_ros.tools.rotor import main
    assert main(["modes", "--speed-rpm", "1000", "--n", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [m["whirl"] for m in out["modes"]] == ["backward", "forward"]
    assert 20 < out["modes"][0]["f_hz"] < 22.5
