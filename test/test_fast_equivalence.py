"""The compiled fast path (``backend: numba``) equals the plain NumPy path on the shipped bags.

For EKF-L and EKF-NL (shipped presets) on bags/set1..set4, estimate z, σ, innovation and NIS
of every sample agree to 1e-9: z, σ and the innovation relative to each component's range
over the run, NIS to 1e-9·(1 + NIS) (1e-7 for the non-shipped Van Loan variant of EKF-NL,
whose plain computation is itself ill-conditioned). The whole-stream compiled loop
(``ParameterEKF.run_arrays``, used by the offline evaluation) equals the plain path to the
same tolerance and the compiled per-step path exactly, and refuses what it cannot do. Also: the EKFConfig default backend is the plain path (the shipped tuned presets say auto), the
rejection errors are the same, bounds on θ (plain update) and the NIS guard still work.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba")

from fdi_ros.bagio.actuator_bag import read_actuator_bag  # noqa: E402
from fdi_ros.estimation.ekf import ParameterEKF, RejectedSample  # noqa: E402
from fdi_ros.evaluation.runner import measurement_arrays  # noqa: E402
from fdi_ros.paramfile import bag_path  # noqa: E402
from fdi_ros.tools.common import load_estimator  # noqa: E402

TOL = 1e-9


def _run(ekf, t, Y, U):
    out = [ekf.step(float(t[k]), Y[k], U[k]) for k in range(len(t))]
    return {"z": np.array([r.z for r in out]), "sigma": np.array([r.sigma for r in out]),
            "innovation": np.array([r.innovation for r in out]),
            "nis": np.array([r.nis for r in out])}


def _assert_same(a, b, what, tol=TOL):
    for key in ("z", "sigma", "innovation"):
        x, y = a[key], b[key]
        scale = np.maximum(np.abs(x).max(axis=0), 1e-300)
        err = (np.abs(x - y) / scale).max()
        assert err <= tol, f"{what}: {key} differs by {err:.3g} of its range"
    err = (np.abs(a["nis"] - b["nis"]) / (1.0 + np.abs(a["nis"]))).max()
    assert err <= tol, f"{what}: NIS differs by {err:.3g}"


@pytest.fixture(scope="module")
def bags():
    return {s: measurement_arrays(read_actuator_bag(bag_path(s)), 0.978)
            for s in ("set1", "set2", "set3", "set4")}


@pytest.mark.parametrize("preset", ["ekf_l", "ekf_nl"])
def test_fast_equals_plain_on_shipped_bags(preset, bags):
    cfg = dataclasses.replace(load_estimator(preset), backend="numpy")
    plain = ParameterEKF(cfg)
    assert plain._fast is None
    fast = ParameterEKF(dataclasses.replace(cfg, backend="numba"))
    assert fast._fast is not None
    for name, (t, Y, U) in bags.items():
        plain.reset()
        fast.reset()
        _assert_same(_run(plain, t, Y, U), _run(fast, t, Y, U), f"{preset} {name}")
        assert np.allclose(plain.P, fast.P, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("preset", ["ekf_l", "ekf_nl"])
def test_fast_van_loan_and_plain_integrators(preset, bags):
    t, Y, U = bags["set3"]
    for kw in ({"q_discretization": "van_loan"}, {"input_noise_std": 0.0},
               {"integrator": "euler", "substeps": 50}):
        cfg = dataclasses.replace(load_estimator(preset), backend="numpy", **kw)
        a = _run(ParameterEKF(cfg), t[:150], Y[:150], U[:150])
        b = _run(ParameterEKF(dataclasses.replace(cfg, backend="numba")), t[:150], Y[:150], U[:150])
        # Van Loan on the stiff soft model at rest exponentiates -F·Δt (e^{20.6} ≈ 1e9) and
        # then cancels it against Φ: the plain computation is itself conditioned only to
        # ~1e-16·1e9; measured differences 1.6e-9 (z) and 2.6e-8 (σ), so 1e-7 there
        tol = 1e-7 if (preset == "ekf_nl" and "q_discretization" in kw) else TOL
        _assert_same(a, b, f"{preset} {kw}", tol)


def test_fast_rejections_and_bounds(bags):
    t, Y, U = bags["set4"]
    cfg = dataclasses.replace(load_estimator("ekf_nl"), backend="numpy")
    plain, fast = ParameterEKF(cfg), ParameterEKF(dataclasses.replace(cfg, backend="numba"))
    for e in (plain, fast):
        e.step(0.0, Y[0], U[0])
    msgs = []
    for e in (plain, fast):
        got = []
        for args in ((0.01, [np.nan, 0.0], U[1]), (0.01, [1.0], U[1]), (0.01, Y[1], [np.inf]),
                     (0.0, Y[1], U[1]), (float("nan"), Y[1], U[1]), (0.01, "x", U[1]),
                     # float64 arrays take the compiled path's own finiteness check (the new
                     # command too, not only the one held over the prediction)
                     (0.01, np.array([np.nan, 0.0]), U[1]), (0.01, Y[1], np.array([np.inf])),
                     (0.0, Y[1], np.array([np.nan])), (float("nan"), np.array([0.0, np.nan]), U[1])):
            with pytest.raises(RejectedSample) as ei:
                e.step(*args)
            got.append(str(ei.value))
            assert (e.t, e.steps) == (0.0, 1)    # refused: the filter is untouched
        msgs.append(got)
    assert msgs[0] == msgs[1]
    # lists are accepted as in the plain path
    a, b = plain.step(0.01, list(Y[1]), list(U[1])), fast.step(0.01, list(Y[1]), list(U[1]))
    assert np.allclose(a.z, b.z, rtol=1e-12, atol=1e-12)
    # bounds on θ: the projection runs (plain update), still equal. (A bound placed exactly
    # at a value the estimate hovers around, e.g. f_a >= 0 without a current fault, is a
    # discontinuous decision on the sign of ~1e-48: any rounding difference flips it.)
    t, Y, U = bags["set3"]
    bcfg = dataclasses.replace(cfg, theta_min=np.array([-0.05, -np.inf]),
                               theta_max=np.array([1.0, np.inf]))
    _assert_same(_run(ParameterEKF(bcfg), t, Y, U),
                 _run(ParameterEKF(dataclasses.replace(bcfg, backend="numba")), t, Y, U), "bounded")


def test_fast_guard_and_backend_option(bags):
    t, Y, U = bags["set3"]
    cfg = dataclasses.replace(load_estimator("ekf_nl"), backend="numpy", guard_nis=1.5, guard_window=5)
    a = [ParameterEKF(cfg).step, ParameterEKF(dataclasses.replace(cfg, backend="numba")).step]
    ra = [[f(float(t[k]), Y[k], U[k]) for k in range(len(t))] for f in a]
    trips = [[r.guard_tripped for r in rr] for rr in ra]
    assert trips[0] == trips[1] and any(trips[0])
    for r0, r1 in zip(*ra):
        assert np.allclose(r0.z, r1.z, rtol=1e-9, atol=1e-9) and np.allclose(r0.sigma, r1.sigma, rtol=1e-9)
    from fdi_ros.estimation.config import ConfigError, EKFConfig
    from fdi_ros.paramfile import config_path, load_params
    d = load_params(config_path("ekf_nl"), "estimator")
    assert EKFConfig.from_dict({**d, "backend": "auto"}).backend == "auto"
    with pytest.raises(ConfigError, match="backend"):
        EKFConfig.from_dict({**d, "backend": "fortran"})
    # the rotor's compiled step is its own (models/rotor_jit.py, test/test_rotor_jit.py), not
    # this fast path: numba is accepted, and the fast path stays off
    rc = EKFConfig.from_dict({**load_params(config_path("rotor"), "estimator"), "backend": "numba"})
    assert ParameterEKF(rc)._fast is None and ParameterEKF(rc)._rotor is not None


@pytest.mark.parametrize("preset", ["ekf_l", "ekf_nl"])
def test_whole_stream_loop_equals_plain_and_per_step(preset, bags):
    """``ParameterEKF.run_arrays`` (one compiled loop over the stream, used by the offline
    evaluation) equals the plain path to 1e-9 and the compiled per-step path exactly."""
    cfg = dataclasses.replace(load_estimator(preset), backend="numpy")
    fcfg = dataclasses.replace(cfg, backend="numba")
    for name, (t, Y, U) in bags.items():
        plain = _run(ParameterEKF(cfg), t, Y, U)
        stepped = _run(ParameterEKF(fcfg), t, Y, U)
        e = ParameterEKF(fcfg)
        got = e.run_arrays(t, Y, U)
        assert got is not None, f"{preset} {name}: stream loop refused clean data"
        Z, SIG, NIS, INN = got
        stream = {"z": Z, "sigma": SIG, "innovation": INN, "nis": NIS}
        _assert_same(plain, stream, f"{preset} {name} stream vs plain")
        for key in ("z", "sigma", "innovation", "nis"):
            np.testing.assert_array_equal(stream[key], stepped[key])
        assert e.steps == len(t) and e.t == float(t[-1])
        # the filter continues from the stream's end as if it had been stepped
        ref = ParameterEKF(fcfg)
        _run(ref, t, Y, U)
        np.testing.assert_array_equal(e.P, ref.P)
        a, b = e.step(float(t[-1]) + 0.01, Y[0], U[0]), ref.step(float(t[-1]) + 0.01, Y[0], U[0])
        np.testing.assert_array_equal(a.z, b.z)


def test_whole_stream_loop_refuses_what_it_cannot_do(bags):
    t, Y, U = bags["set3"]
    cfg = dataclasses.replace(load_estimator("ekf_nl"), backend="numba")
    assert ParameterEKF(dataclasses.replace(cfg, backend="numpy")).run_arrays(t, Y, U) is None
    assert ParameterEKF(dataclasses.replace(cfg, guard_nis=5.0)).run_arrays(t, Y, U) is None
    assert ParameterEKF(dataclasses.replace(cfg, theta_min=np.array([-0.05, -np.inf]),
                                            theta_max=np.array([1.0, np.inf]))).run_arrays(t, Y, U) is None
    Yn = Y.copy()
    Yn[10, 0] = np.nan
    assert ParameterEKF(cfg).run_arrays(t, Yn, U) is None
    t2 = t.copy()
    t2[20] = t2[19]
    assert ParameterEKF(cfg).run_arrays(t2, Y, U) is None
    t3 = t.copy()
    t3[50:] += 5.0        # a gap above max_gap
    assert ParameterEKF(cfg).run_arrays(t3, Y, U) is None
    e = ParameterEKF(cfg)
    e.step(0.0, Y[0], U[0])
    assert e.run_arrays(t, Y, U) is None          # only from a freshly reset filter
    # a sample that overflows the filter (the per-step path raises FilterOverflow there):
    # refused, filter state untouched
    Y2 = Y.copy()
    Y2[30] = 1e300
    e = ParameterEKF(cfg)
    assert e.run_arrays(t, Y2, U) is None
    assert e.t is None and e.steps == 0


def test_offline_runner_stream_equals_per_step(bags, monkeypatch):
    """``evaluation.runner.run`` takes the whole-stream loop on clean data; its decisions and
    arrays are exactly those of the per-sample loop (forced by refusing the stream)."""
    from fdi_ros.bagio.actuator_bag import read_actuator_bag as rd
    from fdi_ros.evaluation import runner
    from fdi_ros.tools.common import load_rules
    cfg = dataclasses.replace(load_estimator("ekf_nl"), backend="numba")
    rules = load_rules("detector_ekf_nl")
    data = rd(bag_path("set4"))
    a = runner.run(data, cfg, rules)
    monkeypatch.setattr(ParameterEKF, "run_arrays", lambda self, t, Y, U: None)
    b = runner.run(data, cfg, rules)
    for key in ("z", "sigma", "nis", "rejected"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    for key in ("stat", "threshold", "active", "level", "gated"):
        for f in getattr(a, key):
            np.testing.assert_array_equal(getattr(a, key)[f], getattr(b, key)[f])
    assert any(a.active[f].any() for f in a.active)   # the comparison covers alarms


@pytest.mark.parametrize("preset", ["ekf_l", "ekf_nl"])
def test_packed_result_equals_checked_path(preset, bags):
    """The per-step fast branch (Python float time, float64 vectors; a PackedStepResult whose
    σ, innovation and S are cut lazily) gives what the fully checked branch gives (time as
    numpy.float64, inputs as lists), field by field and bit for bit."""
    from fdi_ros.estimation.ekf import PackedStepResult, StepResult
    t, Y, U = bags["set2"]
    cfg = dataclasses.replace(load_estimator(preset), backend="numba")
    a, b = ParameterEKF(cfg), ParameterEKF(cfg)
    for k in range(300):
        ra = a.step(float(t[k]), Y[k], U[k])
        rb = b.step(np.float64(t[k]), list(Y[k]), list(U[k]))
        assert isinstance(ra, StepResult)
        assert type(rb) is StepResult
        assert (type(ra) is PackedStepResult) == (k > 0)
        for f in dataclasses.fields(StepResult):
            va, vb = getattr(ra, f.name), getattr(rb, f.name)
            if isinstance(va, np.ndarray):
                assert va.shape == vb.shape and np.array_equal(va, vb), (k, f.name)
            else:
                assert va == vb, (k, f.name)
        assert ra.sigma is ra.sigma and ra.S.shape == (Y.shape[1],) * 2
        assert ra.std(a.names[-1]) == rb.std(b.names[-1])
    assert a.steps == b.steps and np.array_equal(a.z, b.z) and np.array_equal(a.P, b.P)
    r = dataclasses.replace(ra, nis=1.0)          # constructed from fields: an ordinary one
    assert r.nis == 1.0 and np.array_equal(r.sigma, ra.sigma)
