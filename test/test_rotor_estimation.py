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


def test_process_noise_over_gaps_is_psd_and_chained():
    """Qd over a gap of lost samples: Van Loan over one sample, chained (docs/ROTOR.md: a
    single Van Loan exponential over 11 ms gave eigenvalues of −2.5e-3 and, under 22 % sample
    loss, a σ(θ) of 0 — the unbalance "false alarm" at 0.3 s)."""
    from pathlib import Path

    from fdi_ros.estimation.config import EKFConfig
    from fdi_ros.paramfile import load_params
    root = Path(__file__).resolve().parents[1]
    ekf = ParameterEKF(EKFConfig.from_dict(load_params(root / "config/rotor.yaml", "estimator")))
    nx, T = ekf.nx, ekf.T
    Q1 = ekf._discrete_noise(np.zeros(2), T, cache=False)[:nx, :nx]
    Phi = ekf.model.discretize(T).Phi
    for k in (2, 22, 40):
        Q = ekf._discrete_noise(np.zeros(2), k * T, cache=False)[:nx, :nx]
        ref = Q1.copy()
        for _ in range(k - 1):
            ref = Phi @ ref @ Phi.T + Q1
        assert np.linalg.eigvalsh(Q).min() > -1e-12 * np.abs(Q).max()
        assert np.abs(Q - ref).max() <= 1e-9 * np.abs(ref).max()


def test_lossy_stream_keeps_sigma_and_raises_nothing():
    """The reported case: the earlier preset's tuning (θ only, s_a = 1e-4, R = (1 µm)²) on the
    healthy bag with 22 % of the samples dropped in bursts (fixed seed; its longest gap 22 samples):
    σ(θ) stays positive and the unbalance rule raises nothing (before the chained Qd: σ(θ_s)
    fell to 0 at 0.296 s and the rule reported ERROR)."""
    from dataclasses import replace
    from pathlib import Path

    from fdi_ros.bagio.rotor_bag import read_rotor_bag
    from fdi_ros.estimation.config import EKFConfig
    from fdi_ros.evaluation.rotor_detect import ROTOR_TEMPLATE, run_rotor
    from fdi_ros.paramfile import load_params
    root = Path(__file__).resolve().parents[1]
    e = load_params(root / "config/rotor.yaml", "estimator")
    e.update({"plant.bearing_params": [], "estimate": ["theta_c", "theta_s"], "R": 1e-12,
              "Q1": [0.0] * 22 + [1e-4] * 22, "Q2": [1.24e-13] * 2, "P0": list(e["P0"])[:46],
              "theta0": [0.0] * 2, "theta_decay": [0.0] * 2, "theta_min": [-1.0] * 2,
              "theta_max": [1.0] * 2})
    cfg = EKFConfig.from_dict(e)
    dp = {"faults": ["unbalance"], "unbalance": dict(ROTOR_TEMPLATE["unbalance"], C=5.0)}
    d = read_rotor_bag(root / "bags/rotor_measured")
    rng = np.random.default_rng(0)
    keep = np.ones(len(d.t), bool)
    while (~keep).sum() < 0.22 * len(d.t):      # bursts of mean 3.9 samples, as measured
        L = rng.geometric(1 / 3.9); s0 = rng.integers(1, len(d.t) - L); keep[s0:s0 + L] = False
    assert np.diff(np.flatnonzero(keep)).max() == 22     # an 11 ms step (0.274 -> 0.285 s)
    rr = run_rotor(replace(d, t=d.t[keep], y=d.y[keep], u=d.u[keep]), cfg, dp, publish_every=1)
    assert np.all(np.isfinite(rr.sigma["unbalance"])) and np.all(rr.sigma["unbalance"] > 0)
    assert rr.level["unbalance"].max() == 0
