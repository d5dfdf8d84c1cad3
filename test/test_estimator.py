"""Estimator tests: textbook Kalman filter equivalence, χ² consistency, SPD covariance."""
import numpy as np
import pytest
from scipy.linalg import expm

from fdi_ros.estimation.config import ConfigError, EKFConfig
from fdi_ros.estimation.ekf import ParameterEKF, RejectedSample
from fdi_ros.models.actuator import LinearActuator
from fdi_ros.paramfile import config_path, load_params

BASE = dict(model="linear", estimate=["f_a", "f_s"], Q1=[1e-4, 4.0, 1e-8], Q2=[0.01, 1e-6],
            R=[0.09, 4e-6], P0=[1e-4, 1e-2, 1e-6, 0.25, 1e-4], theta_decay=[0.02, 0.01],
            substeps=400, q_discretization="van_loan")


def textbook_kf(cfg, t, Y, U):
    """Discrete KF on the exactly discretised linear augmented model (independent code)."""
    m = LinearActuator()
    n = 5
    T = cfg.sample_time
    Fth = np.log1p(-np.asarray(cfg.theta_decay)) / T
    F = np.zeros((n, n)); F[:3, :3] = m.A; F[:3, 3:] = m.Bp[:, :2]; F[3:, 3:] = np.diag(Fth)
    B = np.zeros((n, 1)); B[:3] = m.Bu
    Qc = np.zeros((n, n)); Qc[:3, :3] = cfg.Q1; Qc[3:, 3:] = cfg.Q2 / T
    H = np.zeros((2, n)); H[0, 1] = 1; H[1, 2] = 1; H[1, 4] = 1 / 0.978
    x = np.concatenate([cfg.x0, cfg.theta0]); P = cfg.P0.copy()
    out = []
    for k in range(len(t)):
        if k:
            dt = t[k] - t[k - 1]
            M = np.zeros((n + 1, n + 1)); M[:n, :n] = F; M[:n, n:] = B
            E = expm(M * dt)
            Phi, Gam = E[:n, :n], E[:n, n:]
            V = np.zeros((2 * n, 2 * n)); V[:n, :n] = -F; V[:n, n:] = Qc; V[n:, n:] = F.T
            EV = expm(V * dt)
            Qd = EV[n:, n:].T @ EV[:n, n:]
            x = Phi @ x + Gam @ U[k - 1]
            P = Phi @ P @ Phi.T + Qd
        S = H @ P @ H.T + cfg.R
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ (Y[k] - H @ x)
        P = (np.eye(n) - K @ H) @ P
        out.append(x.copy())
    return np.array(out)


def _linear_data(seed=0, K=300):
    rng = np.random.default_rng(seed)
    t = np.arange(K) * 0.01
    U = (20 * np.sin(2 * np.pi * 1.3 * t) + 5 * rng.standard_normal(K))[:, None]
    Y = rng.standard_normal((K, 2)) * [0.3, 0.002]
    return t, Y, U


def test_matches_textbook_kalman_filter():
    cfg = EKFConfig.from_dict(BASE)
    t, Y, U = _linear_data()
    ekf = ParameterEKF(cfg)
    got = np.array([ekf.step(t[k], Y[k], U[k]).z for k in range(len(t))])
    ref = textbook_kf(cfg, t, Y, U)
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9)


def test_nees_and_nis_within_chi2_bounds_on_linear_gaussian_model():
    """Simulate the filter's own model (with its noises) and check consistency."""
    from scipy.stats import chi2
    cfg = EKFConfig.from_dict(BASE)
    ekf = ParameterEKF(cfg)
    n, K, runs = ekf.n, 200, 30
    F = None
    nees, nis = [], []
    m = ekf.model
    for r in range(runs):
        rng = np.random.default_rng(100 + r)
        ekf.reset()
        z = rng.multivariate_normal(np.zeros(n), cfg.P0)
        for k in range(K):
            t = k * 0.01
            u = np.array([20 * np.sin(2 * np.pi * t)])
            if k:
                # propagate truth with the filter's exact discretisation + its process noise
                Fm = np.zeros((n, n)); Fm[:3, :3] = m.A; Fm[:3, 3:] = m.Bp[:, :2]; Fm[3:, 3:] = np.diag(ekf.Ftheta)
                Qc = np.zeros((n, n)); Qc[:3, :3] = cfg.Q1; Qc[3:, 3:] = cfg.Q2 / 0.01
                V = np.zeros((2 * n, 2 * n)); V[:n, :n] = -Fm; V[:n, n:] = Qc; V[n:, n:] = Fm.T
                EV = expm(V * 0.01); Phi = EV[n:, n:].T; Qd = Phi @ EV[:n, n:]
                M = np.zeros((n + 1, n + 1)); M[:n, :n] = Fm; M[:3, n] = m.Bu[:, 0]
                Gam = expm(M * 0.01)[:n, n]
                z = Phi @ z + Gam * u_prev[0] + rng.multivariate_normal(np.zeros(n), 0.5 * (Qd + Qd.T))
            y = np.array([z[1], z[2] + z[4] / 0.978]) + rng.multivariate_normal(np.zeros(2), cfg.R)
            res = ekf.step(t, y, u)
            e = z - res.z
            nees.append(e @ np.linalg.solve(ekf.P, e))
            nis.append(res.nis)
            u_prev = u
    nees, nis = np.mean(nees), np.mean(nis)
    N = runs * K
    lo, hi = chi2.ppf([0.005, 0.995], N * n) / N
    assert lo < nees < hi, (nees, lo, hi)
    lo, hi = chi2.ppf([0.005, 0.995], N * 2) / N
    assert lo < nis < hi, (nis, lo, hi)


def test_covariance_stays_symmetric_positive_definite_on_benchmark_data():
    from fdi_ros.bagio.actuator_bag import read_actuator_bag
    cfg = EKFConfig.from_dict(load_params(config_path("ekf_nl"), "estimator"))
    d = read_actuator_bag(config_path("ekf_nl").parent.parent / "bags" / "set4")
    ekf = ParameterEKF(cfg)
    for k in range(len(d.t)):
        ekf.step(d.t[k], [d.n_m[k], d.s_m[k] / 0.978], [d.n_ref[k]])
        assert np.allclose(ekf.P, ekf.P.T)
        assert np.linalg.eigvalsh(ekf.P).min() > 0


def test_rejects_bad_samples_without_touching_the_filter():
    ekf = ParameterEKF(EKFConfig.from_dict(BASE))
    ekf.step(0.0, [0, 0], [0])
    z, P = ekf.z.copy(), ekf.P.copy()
    for y, u, t in (([np.nan, 0], [0], 0.01), ([0, 0, 0], [0], 0.01), ([0, 0], [np.inf], 0.01),
                    ([0, 0], [0], 0.0), ([0, 0], [0], -1.0), ([0, 0], [0], float("nan"))):
        with pytest.raises(RejectedSample):
            ekf.step(t, y, u)
        np.testing.assert_array_equal(ekf.z, z)
        np.testing.assert_array_equal(ekf.P, P)


@pytest.mark.parametrize("key,value,needle", [
    ("R", [0.1, -1.0], "R: matrix must be positive definite"),
    ("Q1", [1, 2], "Q1: expected"),
    ("P0", [1, 0, 0, 0, 1, 0, 0, 0, 1], "P0: expected"),
    ("theta_decay", [0.02, 1.5], "theta_decay"),
    ("model", "quantum", "model: must be one of"),
    ("estimate", ["f_a", "f_x"], "estimate:"),
    ("substeps", 0, "substeps"),
    ("bogus", 1, "unknown estimator parameter"),
    ("load_compensation", 1.5, "load_compensation: must be a rate in"),
    ("load_compensation", 0.3, "load_compensation: needs model 'soft'"),   # BASE is linear
])
def test_config_errors_name_the_parameter(key, value, needle):
    d = dict(BASE)
    d[key] = value
    with pytest.raises(ConfigError, match=needle):
        EKFConfig.from_dict(d)


def test_non_symmetric_covariance_rejected():
    d = dict(BASE, Q2=[1.0, 0.5, 0.0, 1.0])
    with pytest.raises(ConfigError, match="Q2: matrix must be symmetric"):
        EKFConfig.from_dict(d)


@pytest.mark.parametrize("name", ["ekf_l", "ekf_l_seed", "ekf_nl", "ekf_nl_seed"])
def test_shipped_presets_load(name):
    cfg = EKFConfig.from_dict(load_params(config_path(name), "estimator"))
    assert cfg.estimate == ("f_a", "f_s")
    assert cfg.nx == (3 if "ekf_l" in name else 6)


def test_load_compensation_follows_the_load_and_its_removal():
    """The shipped EKF-NL carries set 4's 75 N·m load (5 A of current) as f̂_a ≈ −5 A; its
    load compensation ℓ rises towards −f̂_a during the load (by α per sample, never above
    it), is 0 without a load and drops to 0 at once when the load goes (before the next
    reference step into the limit). ``ell`` is reset with the filter."""
    from fdi_ros.bagio.actuator_bag import read_actuator_bag
    from fdi_ros.evaluation.runner import measurement_arrays
    from fdi_ros.paramfile import bag_path

    d = load_params(config_path("ekf_nl"), "estimator")
    cfg = EKFConfig.from_dict(dict(d, backend="numpy"))
    assert cfg.load_compensation > 0
    data = read_actuator_bag(bag_path("set4_nofault"))
    t, Y, U = measurement_arrays(data, 0.978)
    ekf = ParameterEKF(cfg)
    ell, fa = [], []
    for k in range(len(t)):
        r = ekf.step(float(t[k]), Y[k], U[k])
        ell.append(ekf.ell)
        fa.append(r.value("f_a"))
    ell, fa = np.array(ell), np.array(fa)
    load = np.asarray(data.truth["Q_l"]) > 0
    assert load.any() and (~load).any()
    assert np.all(ell >= 0) and np.all(ell <= np.maximum(-fa, 0) + 1e-12)
    on = np.flatnonzero(load)
    steady = on[20:]                                  # 0.2 s into the load
    assert np.all(np.abs(ell[steady] - 5.0) < 1.0), ell[steady].round(2)
    off = np.flatnonzero(~load & (np.arange(len(t)) > on[-1]))
    assert ell[off[5:]].max() < 0.5, ell[off].round(2)   # gone within 5 samples
    assert ell[:on[0]].max() < 1.0                    # no load: noise only
    ekf.reset()
    assert ekf.ell == 0.0
