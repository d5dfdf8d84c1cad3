"""The compiled actuator backend (``backend: numba``) equals the NumPy backend.

For EKF-L and EKF-NL (shipped presets) on bags/set1..set4, estimate z, σ, innovation and NIS
of every sample agree to 1e-9: z, σ and the innovation relative to each component's range
over the run, NIS to 1e-9·(1 + NIS) (1e-7 for the Van Loan variants of the soft model,
whose NumPy computation is itself ill-conditioned). The same holds over the configuration
matrix of ``test/_ekf_matrix.py`` — every option that changes the arithmetic: model kind,
integrator, sub-steps, Q discretisation, held input noise, load compensation, estimate
subsets, θ decay, θ bounds, max_gap — on a stream with lost samples (other Δt), per step
and for the whole-stream loop. The whole-stream compiled loop (``ParameterEKF.run_arrays``,
used by the offline evaluation) equals the compiled per-step path exactly, and refuses what
it cannot do. Also: the EKFConfig default backend is NumPy (the shipped tuned presets say
auto), the rejection errors are the same, bounds on θ and the NIS guard still work.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba")

from _ekf_matrix import config as matrix_config, matrix, tolerance  # noqa: E402
from fdi_ros.bagio.actuator_bag import read_actuator_bag  # noqa: E402
from fdi_ros.estimation.backends.actuator_numba import ActuatorNumba  # noqa: E402
from fdi_ros.estimation.backends.numpy_backend import NumpyBackend  # noqa: E402
from fdi_ros.estimation.backends.rotor_numba import RotorNumba  # noqa: E402
from fdi_ros.estimation.ekf import ParameterEKF, RejectedSample  # noqa: E402
from fdi_ros.evaluation.runner import measurement_arrays  # noqa: E402
from fdi_ros.paramfile import bag_path  # noqa: E402
from fdi_ros.tools.common import load_estimator  # noqa: E402

TOL = 1e-9


def _run(ekf, t, Y, U):
    out, ell = [], []
    for k in range(len(t)):
        out.append(ekf.step(float(t[k]), Y[k], U[k]))
        ell.append(ekf.ell)
    return {"z": np.array([r.z for r in out]), "sigma": np.array([r.sigma for r in out]),
            "innovation": np.array([r.innovation for r in out]),
            "nis": np.array([r.nis for r in out]), "ell": np.array(ell)}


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
    assert type(plain.backend) is NumpyBackend
    fast = ParameterEKF(dataclasses.replace(cfg, backend="numba"))
    assert type(fast.backend) is ActuatorNumba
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
    # bounds on θ: the projection runs (compiled in the update), still equal. (A bound placed exactly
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
    # the rotor's compiled backend is its own (backends/rotor_numba.py, test/test_rotor_jit.py)
    rc = EKFConfig.from_dict({**load_params(config_path("rotor"), "estimator"), "backend": "numba"})
    assert type(ParameterEKF(rc).backend) is RotorNumba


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
    # θ bounds: projected in the compiled update, so the stream loop takes them
    bcfg = dataclasses.replace(cfg, theta_min=np.array([-0.05, -np.inf]), theta_max=np.array([1.0, np.inf]))
    got = ParameterEKF(bcfg).run_arrays(t, Y, U)
    assert got is not None
    np.testing.assert_array_equal(got[0], _run(ParameterEKF(bcfg), t, Y, U)["z"])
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


# ----------------------------------------------------------------------- configuration matrix
@pytest.fixture(scope="module")
def lossy(bags):
    """bags/set3 with lost samples (Δt of 2 and 4 samples): 320 samples."""
    t, Y, U = bags["set3"]
    keep = np.ones(len(t), bool)
    keep[[40, 41, 90, 150, 151, 152, 200]] = False
    return t[keep], Y[keep], U[keep]


def _run_through(ekf, t, Y, U):
    """:func:`_run` that goes on after a refused sample (a row of NaN; its index in
    ``errors``): a configuration that overflows (the soft model with one RK4 sub-step per
    10 ms) is re-initialised and restarts, in both backends at the same sample."""
    rows, ell, errors = [], [], []
    n, ny = ekf.n, ekf.model.ny
    for k in range(len(t)):
        try:
            r = ekf.step(float(t[k]), Y[k], U[k])
            rows.append((r.z, r.sigma, r.innovation, r.nis))
        except RejectedSample as e:
            errors.append((k, type(e).__name__, str(e)))
            rows.append((np.full(n, np.nan), np.full(n, np.nan), np.full(ny, np.nan), np.nan))
        ell.append(ekf.ell)
    ok = np.array([k not in {e[0] for e in errors} for k in range(len(t))])
    out = {key: np.array([r[i] for r in rows])[ok] for i, key in enumerate(("z", "sigma", "innovation", "nis"))}
    out["ell"] = np.array(ell)
    out["errors"] = errors
    out["index"] = np.flatnonzero(ok)
    return out


@pytest.mark.parametrize("name,model,kw", matrix(), ids=[m[0] for m in matrix()])
def test_every_configuration_option_numba_equals_numpy(name, model, kw, bags, lossy):
    """Per step, the compiled backend equals the NumPy backend to 1e-9 (``_ekf_matrix.tolerance``:
    1e-6 where the soft model's computation amplifies rounding, Euler sub-steps and Van Loan),
    with the same refusals (overflow) at the same samples; the whole-stream loop equals the
    compiled per-step path exactly, or refuses a stream that overflows."""
    tol, uniform = tolerance(model, kw)
    t, Y, U = bags["set3"] if uniform else lossy
    plain = ParameterEKF(matrix_config(model, backend="numpy", **kw))
    fast = ParameterEKF(matrix_config(model, backend="numba", **kw))
    assert type(fast.backend) is ActuatorNumba
    a, b = _run_through(plain, t, Y, U), _run_through(fast, t, Y, U)
    assert a["errors"] == b["errors"]
    _assert_same(a, b, name, tol)
    d = np.sqrt(np.abs(np.diag(plain.P)))      # P to tol of its correlation scale √(PᵢᵢPⱼⱼ)
    assert np.all(np.abs(plain.P - fast.P) <= tol * np.outer(d, d) + 1e-300), name
    # ℓ per sample: equal, and moved when the load compensation is on (the option exercised)
    assert np.abs(a["ell"] - b["ell"]).max() <= tol * max(a["ell"].max(), 1e-300)
    assert (a["ell"].max() > 0) == (plain.ell_alpha > 0)
    e = ParameterEKF(matrix_config(model, backend="numba", **kw))
    got = e.run_arrays(t, Y, U)
    if b["errors"]:
        assert got is None and e.t is None and e.steps == 0
        return
    assert got is not None, name
    for key, v in zip(("z", "sigma", "nis", "innovation"), got):
        np.testing.assert_array_equal(v, b[key])
    np.testing.assert_array_equal(e.P, fast.P)
    assert e.ell == fast.ell


def test_overflow_refused_alike(lossy):
    """A configuration that diverges (the soft model with one RK4 sub-step per 10 ms) overflows
    at the same sample in both backends (FilterOverflow, re-initialised); after the restart
    the two agree again to 1e-9; the stream loop refuses the stream, state untouched."""
    t, Y, U = lossy
    kw = dict(substeps=1)
    a = _run_through(ParameterEKF(matrix_config("soft", backend="numpy", **kw)), t, Y, U)
    b = _run_through(ParameterEKF(matrix_config("soft", backend="numba", **kw)), t, Y, U)
    assert a["errors"] and a["errors"] == b["errors"]
    assert {e[1] for e in a["errors"]} == {"FilterOverflow"}
    last = a["errors"][-1][0]
    after = tuple({k: r[k][r["index"] > last] for k in ("z", "sigma", "innovation", "nis")}
                  for r in (a, b))
    assert len(after[0]["z"]) > 20
    _assert_same(*after, "after the restart")
    e = ParameterEKF(matrix_config("soft", backend="numba", **kw))
    assert e.run_arrays(t, Y, U) is None and e.t is None and e.steps == 0


def test_matrix_covers_every_option():
    """The matrix holds each value of each option at least once (a new option must be added)."""
    seen = {}
    for _, model, kw in matrix():
        cfg = matrix_config(model, **kw)
        for f in ("model", "integrator", "substeps", "q_discretization", "input_noise_std",
                  "load_compensation", "estimate", "max_gap"):
            seen.setdefault(f, set()).add(getattr(cfg, f))
        seen.setdefault("decay", set()).add(bool(np.any(cfg.theta_decay)))
        seen.setdefault("bounded", set()).add(bool(np.any(np.isfinite(cfg.theta_min))))
    assert seen["model"] == {"soft", "linear"}
    assert seen["integrator"] == {"rk4", "euler"} and len(seen["substeps"]) >= 2
    assert seen["q_discretization"] == {"euler", "van_loan"}
    assert {0.0, 1.0} <= seen["input_noise_std"] and {0.0, 0.3} <= seen["load_compensation"]
    assert len(seen["estimate"]) >= 4 and seen["decay"] == {True, False}
    assert seen["bounded"] == {True, False} and 0.0 in seen["max_gap"]
