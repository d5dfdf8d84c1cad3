"""Rotor FE model: frequencies vs closed form, gyroscopic whirl split, discretisation, Jacobians."""
import numpy as np
import pytest
from scipy.linalg import eigh, expm

from fdi_ros.models.base import numerical_jacobians
from fdi_ros.models.rotor import (RotorParams, RotorModel, add_disk, assemble_shaft, build_from_dict,
                                  build_matrices, cowper_circular, guyan_error, modal_damping, rotor_input)
from fdi_ros.models.rotor_modes import damped_modes, rotor_modes
from fdi_ros.models.rotor import RotorMatrices

E, NU, RHO = 2.1e11, 0.3, 7850.0


def pinned_frequencies(L, D, n_el, n_modes=3):
    x = np.linspace(0.0, L, n_el + 1)
    M, K, _ = assemble_shaft(x, D, E, NU, RHO)
    fixed = [0, 1, 4 * n_el, 4 * n_el + 1]            # y, z at both ends
    free = np.setdiff1d(np.arange(M.shape[0]), fixed)
    w2 = eigh(K[np.ix_(free, free)], M[np.ix_(free, free)], eigvals_only=True)
    w = np.sqrt(w2)
    return w[0:2 * n_modes:2], w[1:2 * n_modes:2]     # the two bending planes


def euler_bernoulli(L, D, n):
    A, I = np.pi * D ** 2 / 4, np.pi * D ** 4 / 64
    return (n * np.pi / L) ** 2 * np.sqrt(E * I / (RHO * A))


def timoshenko_exact(L, D, n):
    """Lower root of the simply supported Timoshenko frequency equation (w = sin kx)."""
    A, I = np.pi * D ** 2 / 4, np.pi * D ** 4 / 64
    G = E / (2 * (1 + NU)); kGA = cowper_circular(NU) * G * A
    k = n * np.pi / L
    # (kGA k² − ρAω²)(EI k² + kGA − ρIω²) − (kGA k)² = 0, quadratic in s = ω²
    a = RHO * A * RHO * I
    b = -(kGA * k * k * RHO * I + RHO * A * (E * I * k * k + kGA))
    c = kGA * k * k * (E * I * k * k + kGA) - (kGA * k) ** 2
    s = (-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)
    return np.sqrt(s)


def test_cowper_circular():
    assert cowper_circular(0.3) == pytest.approx(6 * 1.3 / 8.8)


def test_slender_pinned_beam_matches_euler_bernoulli():
    L, D = 1.0, 0.01                                   # L/D = 100
    wy, wz = pinned_frequencies(L, D, 20)
    np.testing.assert_allclose(wy, wz, rtol=1e-7)
    for n in (1, 2, 3):
        assert wy[n - 1] == pytest.approx(euler_bernoulli(L, D, n), rel=2e-3)
        assert wy[n - 1] == pytest.approx(timoshenko_exact(L, D, n), rel=1e-3)


def test_thick_pinned_beam_matches_timoshenko_not_euler_bernoulli():
    L, D = 0.5, 0.1                                    # L/D = 5
    wy, _ = pinned_frequencies(L, D, 40)
    for n in (1, 2, 3):
        wt = timoshenko_exact(L, D, n)
        assert wy[n - 1] == pytest.approx(wt, rel=1e-3)
    # shear + rotary inertia matter here: EB overestimates the 3rd mode clearly
    assert euler_bernoulli(L, D, 3) / wy[2] > 1.15


def _disk_rotor(isotropic=True):
    """Uniform shaft with an overhung-ish disk at 1/4 span on isotropic springs."""
    x = np.linspace(0, 0.8, 9)
    M, K, G = assemble_shaft(x, 0.02, E, NU, RHO)
    add_disk(M, G, 2, 5.0, 0.02, 0.04)
    for nd in (0, 8):
        K[4 * nd, 4 * nd] += 1e6
        K[4 * nd + 1, 4 * nd + 1] += 1e6 if isotropic else 2e6
    C, w = modal_damping(M, K, 0.001)
    names = tuple(f"n{k + 1}_{l}" for k in range(9) for l in ("y", "z", "ty", "tz"))
    return RotorMatrices(M, K, C, G, np.zeros((36, 2)), names, w)


def test_gyroscopics_split_forward_and_backward_whirl():
    mats = _disk_rotor()
    m0 = damped_modes(mats, 0.0, 2)
    assert m0[1].f_hz == pytest.approx(m0[0].f_hz, rel=1e-6)      # double at standstill
    prev_b, prev_f = m0[0].f_hz, m0[1].f_hz
    for Om in (200.0, 500.0, 1000.0):
        m = damped_modes(mats, Om, 2)
        assert [mm.whirl for mm in m] == ["backward", "forward"]
        assert m[0].kappa < -0.99 and m[1].kappa > 0.99             # circular orbits
        assert m[0].f_hz < prev_b and m[1].f_hz > prev_f            # split grows with speed
        prev_b, prev_f = m[0].f_hz, m[1].f_hz
    assert prev_f / prev_b > 1.05


def test_gyroscopic_matrix_skew_and_energy_neutral():
    mats = build_matrices()
    np.testing.assert_allclose(mats.G, -mats.G.T, atol=1e-18)
    np.testing.assert_allclose(mats.M, mats.M.T, rtol=1e-12)
    np.testing.assert_allclose(mats.K, mats.K.T, rtol=1e-10)


def test_rotor_modes_near_rotor_md_facts():
    m = rotor_modes(rpm=1000.0, n_modes=4)
    f = [mm.f_hz for mm in m]
    assert 20.0 < f[0] < 22.5 and 20.0 < f[1] < 22.5
    assert 61.0 < f[2] < 66.0 and 61.0 < f[3] < 66.0
    assert {mm.whirl for mm in m[:2]} == {"forward", "backward"}
    for mm in m:
        assert mm.zeta == pytest.approx(0.01, abs=1e-3)


def test_modal_damping_gives_zeta_on_every_mode_at_standstill():
    p = RotorParams(c_y=(0.0, 0.0), c_z=(0.0, 0.0))
    for mm in rotor_modes(p, rpm=0.0, n_modes=10):
        assert mm.zeta == pytest.approx(0.01, rel=1e-6)


def test_guyan_reduction_error_small_on_lowest_modes():
    err = guyan_error(n_modes=4)
    assert np.all(np.abs(err) < 1e-4)


def test_exact_discretisation_matches_fine_reference():
    m = RotorModel(RotorParams(), reduction="guyan")
    dt = 1e-4
    d = m.discretize(dt)
    theta = RotorParams().theta
    x = 1e-6 * np.ones(m.nx)
    # reference: continuous solution with the harmonic input resolved on a fine grid
    # (exact exponential of A per fine step, force by the trapezoid rule, 200 sub-steps)
    n = 200
    h = dt / n
    Ph = expm(m.A * h)
    xr = x.copy()
    for j in range(n):
        t0, t1 = j * h, (j + 1) * h
        F0 = m.Bw @ np.array([[theta[0], -theta[1]], [theta[1], theta[0]]]) @ rotor_input(t0)
        F1 = m.Bw @ np.array([[theta[0], -theta[1]], [theta[1], theta[0]]]) @ rotor_input(t1)
        xr = Ph @ xr + 0.5 * h * (Ph @ F0 + F1)
    xd = d.step(x, rotor_input(0.0), theta)
    err = np.abs(xd - xr).max() / np.abs(xr).max()
    assert err < 1e-5
    # the ZOH force is measurably worse (the force turns by ΩΔt = 0.6° within a step)
    xz = m.discretize(dt, "zoh").step(x, rotor_input(0.0), theta)
    assert np.abs(xz - xr).max() / np.abs(xr).max() > 10 * err


def test_discrete_steps_chain_over_many_samples():
    """100 exact steps of 1e-4 s equal one exact step of 1e-2 s (the forcing rotates)."""
    m = RotorModel(RotorParams(), reduction="guyan")
    th = np.array([1e-4, 5e-5])
    x = np.zeros(m.nx)
    d = m.discretize(1e-4)
    for k in range(100):
        x = d.step(x, rotor_input(k * 1e-4), th)
    x1 = m.discretize(1e-2).step(np.zeros(m.nx), rotor_input(0.0), th)
    np.testing.assert_allclose(x, x1, rtol=1e-7, atol=1e-9 * np.abs(x1).max())


def test_model_jacobians_match_finite_differences():
    m = build_from_dict({"reduction": "guyan", "unbalance_fraction": 0.2})
    rng = np.random.default_rng(0)
    x = 1e-5 * rng.standard_normal(m.nx)
    u = rotor_input(0.0123)
    p = np.array([3e-5, -1e-5])
    A, Bp, Bu = m.jacobians(x, u, p)
    An, _, _ = numerical_jacobians(m, x, u, p, eps=1e-7)
    _, Bpn, Bun = numerical_jacobians(m, np.zeros(m.nx), u, p, eps=1e-3)   # f is linear in u, p
    for J, Jn in ((A, An), (Bp, Bpn), (Bu, Bun)):
        np.testing.assert_allclose(J, Jn, rtol=1e-5, atol=1e-6 * np.abs(Jn).max())
    Cx, Cp = m.h_jacobians(x, p)
    np.testing.assert_allclose(Cx @ x, m.h(x, p))
    d = m.discretize(1e-4)
    Ad, Bpd, Bud = d.jacobians(x, u, p)
    eps = 1e-9
    for i in range(2):
        dp = np.zeros(2); dp[i] = eps
        np.testing.assert_allclose((d.step(x, u, p + dp) - d.step(x, u, p - dp)) / (2 * eps), Bpd[:, i],
                                   rtol=1e-5, atol=1e-8 * np.abs(Bpd).max())


def test_build_from_dict_validates():
    with pytest.raises(ValueError, match="unknown rotor parameter"):
        build_from_dict({"kz": 1.0})
    with pytest.raises(ValueError, match="not in the model"):
        build_from_dict({"measured": ["n12_y"]})
    m = build_from_dict({"k_z": 7e7, "measured": ["n2_y"]})
    assert m.params.k_z == (7e7, 7e7) and m.output_names == ("n2_y",) and m.nx == 88


def test_bearing_parameters_discretisation_exact_at_grid_points_and_jacobians():
    """kb_n<node> = δ scales a bearing's stiffness: the tabulated map equals RotorModel's own
    exact discretisation at δ = 0 and of the rotor with that bearing changed at a grid point
    (the simulator's bearing-drop model), and its Jacobians are the map's derivatives."""
    from dataclasses import replace

    from fdi_ros.sim.rotor_sim import SCENARIOS, scenario_model
    m0, m1 = scenario_model(replace(SCENARIOS["bearing_drop"], reduction="guyan"))   # node 10: −70 %
    mb = RotorModel(m0.params, None, "guyan", matrices=m0.mats, bearing_params=(2, 10))
    assert mb.param_names == ("theta_c", "theta_s", "kb_n2", "kb_n10") and m0.param_names == ("theta_c", "theta_s")
    d, d0, d1 = mb.discretize(5e-4), m0.discretize(5e-4), m1.discretize(5e-4)
    Phi, Gam, _, _ = d.matrices(np.zeros(4))
    assert np.array_equal(Phi, d0.Phi) and np.array_equal(Gam, d0.Gamma)
    Phi, Gam, _, _ = d.matrices(np.array([0.0, 0.0, 0.0, -0.7]))
    assert np.abs(Phi - d1.Phi).max() <= 1e-12 * np.abs(d1.Phi).max()
    assert np.abs(Gam - d1.Gamma).max() <= 1e-12 * np.abs(d1.Gamma).max()
    rng = np.random.default_rng(3)
    x, u = 1e-6 * rng.standard_normal(mb.nx), np.array([1.1e4, -2e3])
    p = np.array([1e-5, 2e-5, 0.013, -0.347])          # inside grid cells
    A, Bp, Bu = d.jacobians(x, u, p)
    for j, h in enumerate((1e-7, 1e-7, 1e-4, 1e-4)):
        e = np.zeros(4); e[j] = h
        fd = (d.step(x, u, p + e) - d.step(x, u, p - e)) / (2 * h)
        assert np.abs(fd - Bp[:, j]).max() <= 1e-6 * np.abs(Bp[:, j]).max(), j
    fd = np.column_stack([(d.step(x + 1e-9 * np.eye(mb.nx)[i], u, p) - d.step(x, u, p)) / 1e-9
                          for i in range(0, mb.nx, 7)])
    assert np.allclose(fd, A[:, ::7], rtol=1e-5, atol=1e-6 * np.abs(A).max())
    # continuous form: f = A(δ) x + forcing, ∂f/∂δ = ∂A/∂δ x
    A_c, Bp_c, _ = mb.jacobians(x, u, p)
    assert np.allclose(mb.f(x, u, p), A_c @ x + mb.f(np.zeros_like(x), u, p), rtol=1e-12, atol=0)
    assert np.allclose(Bp_c[:, 3], mb._dA[1] @ x)
    with pytest.raises(ValueError, match="not a bearing node"):
        RotorModel(m0.params, None, "guyan", matrices=m0.mats, bearing_params=(3,))
    with pytest.raises(ValueError, match="bearing_params"):
        build_from_dict({"reduction": "guyan", "bearing_params": ["n2"]})


def test_batched_step_with_bearing_parameters_equals_row_by_row():
    """The UKF propagates all sigma points in one call: with bearing parameters each row has
    its own δ and so its own map; rows of a batch must equal single steps."""
    m = build_from_dict({"reduction": "guyan", "measured": ["n3_y", "n3_z", "n9_y", "n9_z"],
                         "rpm": 1000.0, "bearing_params": [2, 10]})
    d = m.discretize(1e-4)
    rng = np.random.default_rng(3)
    X = 1e-6 * rng.standard_normal((5, m.nx))
    P = np.zeros((5, m.np_))
    P[:, :2] = 1e-5 * rng.standard_normal((5, 2))
    P[:, 2:] = rng.uniform(-0.5, 0.5, (5, m.np_ - 2))
    u = np.array([1.0e4, 0.0])
    batch = d.step(X, u, P)
    rows = np.stack([d.step(X[i], u, P[i]) for i in range(5)])
    np.testing.assert_allclose(batch, rows, rtol=1e-10, atol=1e-12 * np.abs(rows).max())
    # without bearing columns a batch shares one map
    m0 = build_from_dict({"reduction": "guyan", "measured": ["n3_y", "n3_z", "n9_y", "n9_z"], "rpm": 1000.0})
    d0 = m0.discretize(1e-4)
    P0 = P[:, :2]
    np.testing.assert_allclose(d0.step(X, u, P0), np.stack([d0.step(X[i], u, P0[i]) for i in range(5)]),
                               rtol=1e-12, atol=1e-20)
