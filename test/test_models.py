"""Model tests: analytic Jacobians vs finite differences, load/current equivalence, simulator."""
import numpy as np
import pytest
from scipy.linalg import expm

from fdi_ros.models.actuator import ActuatorParams, LinearActuator, SoftActuator
from fdi_ros.models.base import Integrator, numerical_jacobians
from fdi_ros.sim.actuator_sim import simulate
from fdi_ros.sim.scenario import Scenario, data_set


@pytest.mark.parametrize("model", [LinearActuator(), SoftActuator()])
def test_jacobians_match_finite_differences(model):
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = rng.normal(size=model.nx) * np.array([1, 0.1, 20, 0.5, 0.01, 0.01][: model.nx])
        u = rng.normal(size=1) * 30
        p = rng.normal(size=3) * np.array([2, 0.01, 50])
        A, Bp, Bu = model.jacobians(x, u, p)
        An, Bpn, Bun = numerical_jacobians(model, x, u, p, eps=1e-7)
        np.testing.assert_allclose(A, An, rtol=1e-5, atol=1e-6 * np.abs(An).max())
        # central differences at eps carry a round-off of about |f_i|·1e-16/eps in row i
        # (the anti-windup row di2 = e·(1 − g) has |f| ≈ |e| ≈ 20 and ∂/∂f_a down to 1e-9)
        atol_row = 1e-8 + 1e-16 * np.abs(model.f(x, u, p)) / 1e-7
        assert np.all(np.abs(Bp - Bpn) <= 1e-5 * np.abs(Bpn) + 10 * atol_row[:, None]), (Bp, Bpn)
        np.testing.assert_allclose(Bu, Bun, rtol=1e-5, atol=1e-8)


def test_soft_antiwindup_gate_jacobian_is_exact_where_it_matters():
    """In the gate's transition band (|i_ref| ≈ imax) the anti-windup row's partials are
    large; wider central differences (smooth there) must agree to 1e-6 relative."""
    m = SoftActuator()
    q = m.params
    for sgn in (1.0, -1.0):
        for de in (-3.0, -0.5, 0.0, 0.5, 3.0):
            e = sgn * de
            i2 = (sgn * (q.imax + 0.2) - q.Kr * e) * q.taui / q.Kr   # i_ref = ±(imax + 0.2 A)
            x = np.array([e + 1.0, i2, 1.0, 0.02, 0.0, 0.0])
            u, p = np.array([5.0]), np.array([0.0, 0.0, 0.0])
            A, Bp, _ = m.jacobians(x, u, p)
            An, Bpn, _ = numerical_jacobians(m, x, u, p, eps=1e-5)
            np.testing.assert_allclose(A[1], An[1], rtol=1e-6, atol=1e-9)
            np.testing.assert_allclose(Bp[1], Bpn[1], rtol=1e-6, atol=1e-9)


def test_soft_antiwindup_freezes_i2_only_when_saturated_and_pushing():
    """di2 = e·(1 − g): ≈ 0 beyond the limit with e pushing further, ≈ e inside the limit
    or when e pulls back; antiwindup = 0 restores the plain integrator di2 = e."""
    m = SoftActuator()
    q = m.params
    off = SoftActuator(q.with_(antiwindup=0.0))
    def x_for(i_ref, e):
        return np.array([e, (i_ref - q.Kr * e) * q.taui / q.Kr, 0.0, 0.0, 0.0, 0.0])
    zero_p, u = np.zeros(3), np.zeros(1)
    for i_ref, e, frozen in [(15.0, 20.0, True), (-15.0, -20.0, True), (15.0, -20.0, False),
                             (-15.0, 20.0, False), (5.0, 20.0, False), (-5.0, -20.0, False)]:
        di2 = m.f(x_for(i_ref, e), u, zero_p)[1]
        if frozen:
            assert abs(di2) < 1e-3 * abs(e)
        else:
            assert di2 == pytest.approx(e, rel=1e-3)
        assert off.f(x_for(i_ref, e), u, zero_p)[1] == pytest.approx(e, rel=1e-15)


def test_antiwindup_parameters_are_validated():
    with pytest.raises(ValueError, match="aw_di"):
        ActuatorParams.from_dict({"aw_di": 0.0})
    with pytest.raises(ValueError, match="antiwindup"):
        ActuatorParams.from_dict({"antiwindup": 2.0})


def test_measurement_jacobian_divides_by_alpha():
    m = SoftActuator()
    Cx, Cp = m.h_jacobians(np.zeros(6), np.zeros(3))
    assert Cp[1, 1] == pytest.approx(1 / 0.978)
    assert Cx[0, 2] == 1 and Cx[1, 4] == 1


def test_linear_model_load_equals_current_fault():
    """A load Q_l at the output is a current fault of −Q_l/(N·Kq): identical derivatives."""
    q = ActuatorParams()
    m = LinearActuator(q)
    x = np.array([0.3, 5.0, 0.02])
    u = np.array([10.0])
    d_load = m.f(x, u, np.array([0.0, 0.0, 75.0]))
    d_curr = m.f(x, u, np.array([-75.0 / (q.N * q.Kq), 0.0, 0.0]))
    np.testing.assert_allclose(d_load, d_curr, rtol=1e-12, atol=1e-12)
    assert 75.0 / (q.N * q.Kq) == pytest.approx(5.0)


def test_rk4_matches_matrix_exponential_on_linear_model():
    m = LinearActuator()
    x0 = np.array([0.1, 2.0, 0.01])
    u = np.array([20.0])
    p = np.array([1.0, 0.0, 10.0])
    dt = 0.01
    # exact ZOH solution via the augmented exponential
    n = 3
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = m.A
    M[:n, n] = m.Bu @ u + m.Bp @ p
    exact = (expm(M * dt) @ np.concatenate([x0, [1.0]]))[:n]
    got = Integrator("rk4", 100)(m, x0, u, p, dt)
    np.testing.assert_allclose(got, exact, rtol=1e-9, atol=1e-12)


def test_closed_loop_simulation_reproducible_and_batch_independent():
    s = data_set(3, seed=5)
    a = simulate(s)
    b, _ = simulate([s, s.with_(seed=6)])
    np.testing.assert_array_equal(a.n_m_meas, b.n_m_meas)
    np.testing.assert_array_equal(a.s_m_meas, b.s_m_meas)


def test_simulator_linear_plant_tracks_reference_and_shows_faults():
    r = simulate(data_set(1))
    k = int(round(1.19 / 0.01))
    # position loop settles: the *measured* position follows the reference
    assert abs(r.s_m_meas[k] - 0.05) < 0.003
    # the load of 75 N·m needs +5 A from the velocity integrator: i2 = 5·taui/Kr
    k2 = int(round(2.2 / 0.01))
    q = ActuatorParams()
    assert r.x_true[k2, 1] == pytest.approx(5.0 * q.taui / q.Kr, rel=0.02)
    # the sensor fault is in the measurement at 0.8 s (ramp half-way): 0.0125 rad
    assert r.f_s[80] == pytest.approx(0.0125)


def test_complex_model_converges_with_substeps():
    s = Scenario(model="complex", duration=0.8, reference=((0.0, 0.0), (0.1, 0.15)), F_s=0.0, F_a=0.0,
                 Q_l=0.0)
    a = simulate(s, substeps=200)
    b = simulate(s, substeps=800)
    err = np.abs(a.x_true[:, 4] - b.x_true[:, 4]).max()
    assert err < 2e-4 * 0.15 / 0.15  # position error well below the 2 mrad sensor noise


@pytest.mark.parametrize("ell", [0.0, 3.0, 9.0])
def test_soft_clip_limit_and_load_compensation_jacobians(ell):
    """The softplus current limit (limit_width > 0) with the estimator's load compensation ℓ
    (p's known fourth entry, held): analytic ∂f/∂x and ∂f/∂p[:3] against central differences,
    across the limit (|i_ref + ℓ| from 0 to beyond imax)."""
    m = SoftActuator(ActuatorParams(limit_width=0.5))
    rng = np.random.default_rng(3)
    eps = 1e-7
    for _ in range(20):
        x = rng.normal(size=6) * np.array([40, 1.0, 40, 0.5, 0.01, 0.01])
        u = rng.normal(size=1) * 30
        p = np.concatenate([rng.normal(size=3) * np.array([3, 0.01, 50]), [ell]])
        A, Bp, _ = m.jacobians(x, u, p)
        for j in range(6):
            dx = np.zeros(6)
            dx[j] = eps
            col = (m.f(x + dx, u, p) - m.f(x - dx, u, p)) / (2 * eps)
            atol = 1e-8 + 1e-16 * np.abs(m.f(x, u, p)) / eps
            assert np.all(np.abs(A[:, j] - col) <= 1e-5 * np.abs(col) + 10 * atol), (j, A[:, j], col)
        ep = 1e-5      # deep in the limit ∂f/∂f_a is ~1e-3 of |f|/A: a wider step for p
        for j in range(3):
            dp = np.zeros(4)
            dp[j] = ep
            col = (m.f(x, u, p + dp) - m.f(x, u, p - dp)) / (2 * ep)
            atol = 1e-8 + 2.2e-16 * np.abs(m.f(x, u, p)) / ep
            assert np.all(np.abs(Bp[:, j] - col) <= 1e-5 * np.abs(col) + 10 * atol), (j, Bp[:, j], col)


def test_load_compensation_moves_the_limit_to_the_plants():
    """With ℓ = the load current the filter carries as f_a = −ℓ, the drive current
    lim(PI + f_a + ℓ) − ℓ is the plant's lim(PI) − ℓ: in the limit the torque no longer
    depends on f_a as it did without ℓ (lim(PI − ℓ) there)."""
    from fdi_ros.models.actuator import current_limit

    q = ActuatorParams(limit_width=0.5)
    m = SoftActuator(q)
    x = np.array([300.0, 1.5, 0.0, 0.0, 0.0, 0.0])      # demand Kr·(300 + 50) = 35 A: saturated
    u = np.array([300.0])
    ell = 5.0
    with_ell = m.f(x, u, np.array([-ell, 0.0, 0.0, ell]))
    without = m.f(x, u, np.array([-ell, 0.0, 0.0]))
    i_pi = q.Kr * (x[0] - x[2] + x[1] / q.taui)
    expect = (q.Kq * (current_limit(q, i_pi)[0] - ell) - q.Qcm * 0.0) / q.Jm
    assert with_ell[2] == pytest.approx(expect, rel=1e-9)
    # without ℓ the filter's drive would deliver the limit itself: 5 A more than the plant
    assert (without[2] - with_ell[2]) * q.Jm / q.Kq == pytest.approx(ell, rel=1e-3)
