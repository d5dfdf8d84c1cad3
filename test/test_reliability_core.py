"""Reliability of the ROS-free cores and tools (issue 6): bad input never crashes, hangs or
corrupts the filter; malformed files give one-line errors and a non-zero exit.

- the measurement adapter (``_measurement``/``measurement_problem``): names in another order
  give the identical measurement, missing names / wrong lengths / empty messages / NaN / ±inf
  give NaN and a reason;
- ``ParameterEKF.step`` on NaN/±inf, wrong sizes, non-numeric data, repeated, backward,
  non-finite and far-future stamps (``TimeGap``, ``max_gap``): rejected, and a twin filter fed
  only the accepted samples stays bit-for-bit equal (nothing leaked into the state);
- a property-based test (hypothesis, derandomised, bounded) over thousands of random valid
  and malformed samples for the estimator and the detector cores: estimate finite, P
  symmetric positive definite, levels valid, no exception but ``RejectedSample``;
- numerical health: 2·10⁴ steps of noisy data keep P SPD and bounded (10⁶: ``bench/``);
- the NIS divergence guard trips on a wrong-model/sensor-jump input and re-initialises;
- ``fdi eval``/``fdi calibrate`` on corrupt, truncated and topic-less bags and on malformed
  parameter files: one-line error naming the problem, exit 2 (1 for ``fdi eval`` with
  several bags, which still evaluates the good ones).
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fdi_ros.bagio.actuator_bag import _command, _measurement, measurement_problem
from fdi_ros.detection.detector import ERROR, OK, WARN, Detector, FaultRule
from fdi_ros.estimation.config import ConfigError, EKFConfig
from fdi_ros.estimation.ekf import FilterOverflow, ParameterEKF, RejectedSample, TimeGap
from fdi_ros.paramfile import config_path, load_params

pytestmark = pytest.mark.timeout(240)


def _fast_backend():
    try:
        from fdi_ros.models.actuator_jit import available
        return "numba" if available() else "numpy"
    except Exception:
        return "numpy"


def cfg(preset="ekf_l", **kw):
    d = load_params(config_path(preset), "estimator")
    d.update(kw)
    return EKFConfig.from_dict(d)


class Msg:
    """A duck-typed sensor_msgs/JointState (the adapter reads only these fields)."""

    def __init__(self, name, position, velocity):
        self.name, self.position, self.velocity = list(name), list(position), list(velocity)


NAN = math.nan


# ----------------------------------------------------------------------------- adapter
def test_names_in_another_order_give_the_same_measurement():
    a = Msg(["motor", "servo"], [NAN, 0.0123], [4.5, NAN])
    b = Msg(["servo", "motor"], [0.0123, NAN], [NAN, 4.5])
    c = Msg(["servo", "extra", "motor"], [0.0123, 7.0, NAN], [NAN, 9.0, 4.5])
    assert _measurement(a) == _measurement(b) == _measurement(c) == (4.5, 0.0123)
    assert measurement_problem(a) is measurement_problem(b) is measurement_problem(c) is None
    assert _command(Msg(["x", "motor"], [], [1.0, 2.0])) == 2.0


@pytest.mark.parametrize("msg, why", [
    (Msg([], [], []), "no 'motor' in name []"),                                  # empty message
    (Msg(["motor"], [NAN], [1.0]), "no 'servo'"),                               # missing name
    (Msg(["motor", "servo"], [NAN], [1.0, NAN]), "position has 1 values for 2 names"),
    (Msg(["motor", "servo"], [NAN, 0.1], [1.0, NAN, 3.0]), "velocity has 3 values"),
    (Msg(["motor", "servo"], [NAN, 0.1], [NAN, NAN]), "velocity[motor] is nan"),
    (Msg(["motor", "servo"], [NAN, math.inf], [1.0, NAN]), "position[servo] is inf"),
    (Msg(["motor", "servo"], [NAN, 0.1], [-math.inf, NAN]), "velocity[motor] is -inf"),
])
def test_malformed_measurements_are_nan_with_a_reason(msg, why):
    assert why in measurement_problem(msg)
    assert not all(math.isfinite(v) for v in _measurement(msg))


def test_malformed_commands_are_nan():
    for m in (Msg([], [], []), Msg(["servo"], [], [1.0]), Msg(["motor"], [], []),
              Msg(["motor"], [], [1.0, 2.0])):
        assert math.isnan(_command(m))


# ----------------------------------------------------------------------------- EKF core
BAD_SAMPLES = [  # (what, t offset from the previous sample, y, u)
    ("NaN measurement", 0.01, [NAN, 0.0], [0.0]),
    ("+inf measurement", 0.01, [math.inf, 0.0], [0.0]),
    ("-inf measurement", 0.01, [0.0, -math.inf], [0.0]),
    ("inf command", 0.01, [0.0, 0.0], [math.inf]),
    ("NaN command", 0.01, [0.0, 0.0], [NAN]),
    ("too long", 0.01, [0.0, 0.0, 0.0], [0.0]),
    ("too short", 0.01, [0.0], [0.0]),
    ("empty", 0.01, [], [0.0]),
    ("empty command", 0.01, [0.0, 0.0], []),
    ("not numeric", 0.01, ["a", "b"], [0.0]),
    ("None", 0.01, None, [0.0]),
    ("repeated stamp", 0.0, [0.0, 0.0], [0.0]),
    ("backwards", -0.005, [0.0, 0.0], [0.0]),
    ("looped bag", -5.0, [0.0, 0.0], [0.0]),
    ("NaN stamp", NAN, [0.0, 0.0], [0.0]),
    ("inf stamp", math.inf, [0.0, 0.0], [0.0]),
    ("far future", 3.2e9, [0.0, 0.0], [0.0]),
    ("beyond max_gap", 1.5, [0.0, 0.0], [0.0]),
]


@pytest.mark.parametrize("preset", ["ekf_l", "ekf_nl"])
@pytest.mark.parametrize("backend", ["numpy", _fast_backend()])
def test_bad_samples_never_reach_the_filter_state(preset, backend):
    """Interleave every bad sample with valid ones: each is rejected, and the filter equals
    (bit for bit) a twin that only ever saw the valid samples."""
    c = cfg(preset, backend=backend)
    a, b = ParameterEKF(c), ParameterEKF(c)
    rng = np.random.default_rng(3)
    t = 0.0
    for what, dt, y, u in BAD_SAMPLES:
        yv, uv = rng.normal(0, [0.3, 0.002]), [rng.normal(0, 10)]
        ra, rb = a.step(t, yv, uv), b.step(t, yv, uv)
        assert np.array_equal(ra.z, rb.z) and np.array_equal(a.P, b.P)
        z, P = a.z.copy(), a.P.copy()
        with pytest.raises(RejectedSample):
            a.step(t + dt, y, u)
        assert np.array_equal(a.z, z) and np.array_equal(a.P, P) and a.t == t, what
        t += 0.01
    assert np.all(np.isfinite(a.z)) and np.linalg.eigvalsh(a.P).min() > 0


def test_far_future_stamp_raises_timegap_quickly_and_gap_below_max_is_predicted():
    import time
    c = cfg("ekf_nl")
    e = ParameterEKF(c)
    e.step(0.0, [0.0, 0.0], [0.0])
    t0 = time.perf_counter()
    with pytest.raises(TimeGap, match="max_gap"):
        e.step(1e6, [0.0, 0.0], [0.0])        # would be 2·10⁹ RK4 sub-steps
    assert time.perf_counter() - t0 < 0.5
    r = e.step(0.9, [0.0, 0.0], [0.0])         # a 0.9 s gap (90 samples lost): predicted
    assert np.all(np.isfinite(r.z)) and np.linalg.eigvalsh(e.P).min() > 0
    assert r.sigma[-2] > 0.1 * math.sqrt(c.P0[-2, -2])   # uncertainty grew over the gap
    off = ParameterEKF(dataclasses.replace(c, max_gap=0.0))
    off.step(0.0, [0.0, 0.0], [0.0])
    assert off.step(2.0, [0.0, 0.0], [0.0]).t == 2.0   # max_gap 0: no limit


@pytest.mark.parametrize("v", [-1.0, True, "1", float("nan"), float("inf")])
def test_max_gap_config_errors(v):
    with pytest.raises(ConfigError, match="max_gap"):
        cfg("ekf_l", max_gap=v)


# ----------------------------------------------------------------------------- property tests
_finite = st.floats(-1e3, 1e3, allow_nan=False)
_weird = st.sampled_from([NAN, math.inf, -math.inf, 1e300, -1e300, 1e12])
_sample = st.one_of(
    # valid: a step forward with plausible or outlying values
    st.tuples(st.just("ok"), st.floats(1e-4, 0.05), st.tuples(st.floats(-50, 50), st.floats(-0.5, 0.5)),
              st.floats(-200, 200)),
    st.tuples(st.just("outlier"), st.floats(1e-4, 0.05), st.tuples(_finite, st.floats(-10, 10)), _finite),
    # malformed values
    st.tuples(st.just("bad_y"), st.floats(1e-4, 0.05), st.tuples(st.one_of(_finite, _weird), _weird),
              st.floats(-200, 200)),
    st.tuples(st.just("bad_u"), st.floats(1e-4, 0.05), st.tuples(st.floats(-50, 50), st.floats(-0.5, 0.5)),
              _weird),
    st.tuples(st.just("size"), st.floats(1e-4, 0.05), st.lists(st.floats(-1, 1), max_size=4).filter(
        lambda v: len(v) != 2), st.floats(-1, 1)),
    # malformed time: repeated, backwards, jump ahead, non-finite
    st.tuples(st.just("time"), st.one_of(st.just(0.0), st.floats(-10, -1e-6), st.floats(1.01, 1e9),
                                         st.sampled_from([NAN, math.inf, -math.inf])),
              st.tuples(st.floats(-50, 50), st.floats(-0.5, 0.5)), st.floats(-200, 200)),
)

_counts = {"ok": 0, "rejected": 0}


def _check_invariants(e):
    assert np.all(np.isfinite(e.z))
    assert np.array_equal(e.P, e.P.T)
    assert np.linalg.eigvalsh(e.P).min() > 0


def _run_ekf(e, twin, samples):
    t = 0.0
    e.reset()
    twin.reset()
    for kind, dt, y, u in samples:
        z, P = e.z.copy(), e.P.copy()
        try:
            r = e.step(t + dt, list(y), [u])
        except FilterOverflow:       # absurd but finite values (1e300): re-initialised
            _counts["rejected"] += 1
            assert e.t is None and np.array_equal(e.P, e.config.P0)
            twin.reset()
            continue
        except RejectedSample:
            _counts["rejected"] += 1
            assert np.array_equal(e.z, z) and np.array_equal(e.P, P)
            assert kind != "ok", (dt, y, u)          # a plausible sample is never refused
            continue
        assert len(y) == 2 and all(math.isfinite(v) for v in (*y, u)), (kind, dt, y, u)
        assert kind != "time" or e.steps == 1       # a bad stamp only on the very first sample
        _counts["ok"] += 1
        rt = twin.step(t + dt, list(y), [u])
        assert np.array_equal(r.z, rt.z) and np.array_equal(e.P, twin.P)
        assert np.all(np.isfinite(r.sigma)) and math.isfinite(r.nis) and r.nis >= 0
        t = e.t
        _check_invariants(e)


_PROP = settings(max_examples=60, derandomize=True, deadline=None, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
_EKF_CACHE = {}


def _filters(preset, backend, **kw):
    key = (preset, backend, tuple(sorted(kw.items())))
    if key not in _EKF_CACHE:
        c = cfg(preset, backend=backend, **kw)
        _EKF_CACHE[key] = (ParameterEKF(c), ParameterEKF(c))
    return _EKF_CACHE[key]


@settings(_PROP, max_examples=200)
@given(st.lists(_sample, min_size=10, max_size=60))
def test_property_ekf_nl_random_samples(samples):
    _run_ekf(*_filters("ekf_nl", _fast_backend(), guard_nis=50.0, guard_window=5), samples)


@settings(_PROP, max_examples=40)
@given(st.lists(_sample, min_size=10, max_size=40))
def test_property_ekf_l_plain_path_random_samples(samples):
    _run_ekf(*_filters("ekf_l", "numpy"), samples)


def test_property_tests_saw_thousands_of_samples():
    """Run after the two property tests (file order): they fed thousands of samples, both
    accepted and rejected ones."""
    if _counts["ok"] == 0:
        pytest.skip("property tests not run in this session")
    print(f"property tests: {_counts['ok']} accepted, {_counts['rejected']} rejected samples")
    assert _counts["ok"] + _counts["rejected"] >= 2000
    assert _counts["ok"] >= 500 and _counts["rejected"] >= 500


_RULES = [FaultRule.from_dict("actuator_current", {"C": 3.0, "warmup": 0.05}),
          FaultRule.from_dict("position_sensor", {"rule": "cusum", "k": 0.5, "h": 4.0, "on_count": 2}),
          FaultRule.from_dict("actuator_current", {"rule": "rebase", "C": 3.0, "nis_gate": 40.0,
                                                   "tau": 0.5, "off_count": 2})]
_num = st.one_of(st.floats(-1e6, 1e6), _weird, st.just(0.0), st.floats(-1, 0))
_est = st.tuples(st.floats(-1e3, 1e3) | _weird, st.floats(1e-9, 1e3) | _num)


@_PROP
@given(st.lists(st.tuples(st.floats(-1, 1) | st.sampled_from([NAN, math.inf, 1e9]),
                          st.dictionaries(st.sampled_from(["f_a", "f_s", "junk"]), _est, max_size=3),
                          st.none() | _num), min_size=1, max_size=80))
def test_property_detector_random_estimates(steps):
    for r in _RULES:
        det = Detector([dataclasses.replace(r, fault="x")])
        t = 0.0
        for dt, est, nis in steps:
            t = t + dt if math.isfinite(dt) else dt
            (s,) = det.step(t, est, nis)
            assert s.level in (OK, WARN, ERROR)
            mean, sigma = est.get(r.param, (NAN, NAN))
            valid = math.isfinite(mean) and math.isfinite(sigma) and sigma > 0
            if not valid:
                assert s.level == ERROR and "no valid estimate" in s.message
            else:
                assert not math.isnan(s.statistic) and s.message
            if not math.isfinite(t):
                t = 0.0
                det.reset()


# ----------------------------------------------------------------------------- numerical health
def linear_data(K, seed=0, T=0.01):
    """Noisy closed-form data of the linear actuator (exact ZOH discretisation), a square-wave
    speed demand with noise; ``y = [n_m, s_m/α]``."""
    from scipy.linalg import expm

    from fdi_ros.models.actuator import LinearActuator
    m = LinearActuator()
    n = m.nx
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = m.A, m.Bu
    E = expm(M * T)
    Phi, Gam = E[:n, :n], E[:n, n]
    rng = np.random.default_rng(seed)
    x = np.zeros(n)
    k = np.arange(K)
    U = 30.0 * np.sign(np.sin(2 * np.pi * k * T / 2.0)) + rng.normal(0, 1.0, K)
    W = rng.normal(0, 1, (K, n)) * np.sqrt(np.array([1e-4, 4.0, 1e-8]) * T)
    Y = np.empty((K, 2))
    for i in range(K):
        Y[i] = (x[1] + rng.normal(0, 0.3), x[2] + rng.normal(0, 0.002 / 0.978))
        x = Phi @ x + Gam * U[i] + W[i]
    return k * T, Y, U


def covariance_health(ekf, t, Y, U, every=1):
    """Run the filter; → dict of the extreme eigenvalues of P and the largest |z|."""
    lo, hi, zmax, nis = math.inf, 0.0, 0.0, 0.0
    for i in range(len(t)):
        r = ekf.step(t[i], Y[i], [U[i]])
        nis += r.nis
        if i % every == 0:
            P = ekf.P
            assert np.array_equal(P, P.T)
            ev = np.linalg.eigvalsh(P)
            lo, hi = min(lo, ev[0]), max(hi, ev[-1])
            zmax = max(zmax, float(np.abs(r.z).max()))
    return dict(min_eig=lo, max_eig=hi, max_abs_z=zmax, nis_mean=nis / len(t))


def test_covariance_spd_and_bounded_over_20000_noisy_steps():
    K = 20000
    t, Y, U = linear_data(K, seed=7)
    c = cfg("ekf_l", backend=_fast_backend())
    h = covariance_health(ParameterEKF(c), t, Y, U, every=1)
    print("ekf_l 2e4 steps:", h)
    assert h["min_eig"] > 0
    assert h["max_eig"] < 10 * np.linalg.eigvalsh(c.P0).max() + 10   # bounded: no growth
    assert h["nis_mean"] < 3.5           # no divergence (ekf_l's Q is tuned for the real plant)
    # second half: steady state, same bounds as the first (no slow drift)
    e = ParameterEKF(c)
    h1 = covariance_health(e, t[:K // 2], Y[:K // 2], U[:K // 2], every=50)
    P_mid = e.P.copy()
    covariance_health(e, t[K // 2:], Y[K // 2:], U[K // 2:], every=50)
    assert np.allclose(np.diag(e.P), np.diag(P_mid), rtol=0.5), (np.diag(P_mid), np.diag(e.P))
    assert h1["min_eig"] > 0


# ----------------------------------------------------------------------------- divergence guard
@pytest.mark.parametrize("backend", ["numpy", _fast_backend()])
def test_divergence_guard_resets_on_a_sensor_jump(backend):
    """A speed-sensor jump of +40 rad/s that no fault parameter explains: the NIS leaves its
    χ² band, the guard (mean NIS over 20 samples > 25) re-initialises the filter, and the
    estimate after the trip is the prior (σ = √P0), not a confident wrong value."""
    K = 400
    t, Y, U = linear_data(K, seed=2)
    Y = Y.copy()
    Y[200:, 0] += 40.0
    c = cfg("ekf_l", backend=backend, guard_nis=25.0, guard_window=20)
    e = ParameterEKF(c)
    trips, res = [], []
    for i in range(K):
        r = e.step(t[i], Y[i], [U[i]])
        res.append(r)
        if r.guard_tripped:
            trips.append(i)
            np.testing.assert_array_equal(r.z, np.concatenate([c.x0, c.theta0]))
            np.testing.assert_allclose(r.sigma, np.sqrt(np.diag(c.P0)))
        _check_invariants(e)
    assert trips and trips[0] >= 200 and trips[0] < 200 + 20 + 5, trips
    assert not any(r.guard_tripped for r in res[:200])
    off = ParameterEKF(cfg("ekf_l", backend=backend))          # guard off: never trips
    assert not any(off.step(t[i], Y[i], [U[i]]).guard_tripped for i in range(K))


# ----------------------------------------------------------------------------- tools
def _write_params(path, node, params):
    path.write_text(yaml.safe_dump({node: {"ros__parameters": params}}))
    return str(path)


def _est_params(**change):
    d = load_params(config_path("ekf_l"), "estimator")
    d["backend"] = _fast_backend()
    for k, v in change.items():
        if v is None:
            d.pop(k, None)
        else:
            d[k] = v
    return d


def _det_params(**change):
    d = {"faults": ["actuator_current", "position_sensor"],
         "actuator_current": {"rule": "threshold", "C": 3.0},
         "position_sensor": {"rule": "threshold", "C": 3.0}}
    for k, v in change.items():
        f, key = k.split("__")
        if v is None:
            d[f].pop(key)
        else:
            d[f][key] = v
    return d


def _one_line_error(capsys, rc, needle, code=2):
    out = capsys.readouterr()
    lines = [ln for ln in out.err.splitlines() if ln.strip()]
    assert rc == code, out
    needles = (needle,) if isinstance(needle, str) else needle
    assert len(lines) == 1 and "error" in lines[0] and any(n in lines[0] for n in needles), out.err
    assert "Traceback" not in out.err


@pytest.mark.parametrize("change, needle", [
    ({"Q4": 1.0}, "unknown estimator parameter(s) ['Q4']"),
    ({"Q1": "large"}, "Q1"),
    ({"substeps": "20"}, "substeps"),
    ({"R": [0.09, -4e-6]}, "R: matrix must be positive definite"),
    ({"Q2": [0.16, -1.0]}, "Q2: matrix must be positive semi-definite"),
    ({"P0": [1, 0.5, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1]}, "P0: matrix must be symmetric"),
    ({"R": None}, "R: missing"),
    ({"plant": {"alpha": "x"}}, "plant"),
    ({"max_gap": -1}, "max_gap"),
])
def test_fdi_eval_bad_estimator_file(tmp_path, capsys, change, needle):
    from fdi_ros.tools import eval as ev
    f = _write_params(tmp_path / "est.yaml", "estimator", _est_params(**change))
    d = _write_params(tmp_path / "det.yaml", "detector", _det_params())
    _one_line_error(capsys, ev.main(["set4", "--estimator", f, "--detector", d]), needle)


@pytest.mark.parametrize("change, needle", [
    ({"actuator_current__C": None}, "actuator_current.C: threshold multiplier missing"),
    ({"position_sensor__C": "high"}, "position_sensor.C"),
    ({"actuator_current__C": -2.0}, "actuator_current.C"),
    ({"actuator_current__colour": "red"}, "unknown setting(s) ['colour']"),
    ({"position_sensor__on_count": 1.5}, "position_sensor.on_count"),
])
def test_fdi_eval_bad_detector_file(tmp_path, capsys, change, needle):
    from fdi_ros.tools import eval as ev
    f = _write_params(tmp_path / "est.yaml", "estimator", _est_params())
    d = _write_params(tmp_path / "det.yaml", "detector", _det_params(**change))
    _one_line_error(capsys, ev.main(["set4", "--estimator", f, "--detector", d]), needle)


def test_fdi_eval_bad_parameter_file_shapes(tmp_path, capsys):
    from fdi_ros.tools import eval as ev
    bad = tmp_path / "bad.yaml"
    for text, needle in (("estimator: [1, 2\n", "not valid YAML"), ("- 1\n- 2\n", "expected a map"),
                         ("other_node:\n  ros__parameters: {a: 1}\n", "no section for node 'estimator'"),
                         ("estimator:\n  ros__parameters: 3\n", "ros__parameters")):
        bad.write_text(text)
        _one_line_error(capsys, ev.main(["set4", "--estimator", str(bad)]), needle)
    _one_line_error(capsys, ev.main(["set4", "--estimator", str(tmp_path / "none.yaml")]), "none.yaml")


def _bad_bags(tmp_path):
    """A corrupt bag, a truncated one, one without the expected topics, a missing path."""
    import shutil

    from fdi_ros.paramfile import bag_path
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "corrupt.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    (corrupt / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9}\n")
    trunc = tmp_path / "truncated"
    shutil.copytree(bag_path("set4"), trunc)
    mcap = next(trunc.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    notopic = tmp_path / "no_topics"
    ts = get_typestore(Stores.ROS2_JAZZY)
    with Writer(notopic, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/other/topic", "std_msgs/msg/String", typestore=ts)
        w.write(c, 1, ts.serialize_cdr(ts.types["std_msgs/msg/String"](data="x"), "std_msgs/msg/String"))
    return {"corrupt": (corrupt, ("cannot open bag",)),
            "truncated": (trunc, ("corrupt or truncated", "cannot open bag")),
            "no_topics": (notopic, ("has no /actuator/joint_states topic",)),
            "missing": (tmp_path / "missing", ("does not exist", "no bag named"))}


def test_fdi_eval_reports_each_bad_bag_and_evaluates_the_others(tmp_path, capsys):
    from fdi_ros.tools import eval as ev
    bad = _bad_bags(tmp_path)
    f = _write_params(tmp_path / "est.yaml", "estimator", _est_params())
    out_json = tmp_path / "r.json"
    args = [str(bad["corrupt"][0]), "set4", str(bad["truncated"][0]), str(bad["no_topics"][0]),
            "set3", str(bad["missing"][0])]
    rc = ev.main(args + ["--estimator", f, "--detector", "detector_ekf_nl", "--json", str(out_json)])
    out = capsys.readouterr()
    assert rc == 1, out
    err = [ln for ln in out.err.splitlines() if ln.strip()]
    assert len(err) == 4 and "Traceback" not in out.err, out.err
    for name, (p, needle) in bad.items():
        assert any(str(p.name) in ln and any(n in ln for n in needle) for ln in err), (name, out.err)
    assert "set4:" in out.out and "set3:" in out.out
    res = json.loads(out_json.read_text())["bags"]
    assert res["set4"]["samples"] == 300 and res["set3"]["samples"] == 300
    assert all("error" in res[str(p)] for p, _ in bad.values())


def test_fdi_calibrate_errors_are_one_line(tmp_path, capsys):
    from fdi_ros.tools import calibrate as cal
    bad = _bad_bags(tmp_path)
    f = _write_params(tmp_path / "est.yaml", "estimator", _est_params(R=[0.09, -1.0]))
    _one_line_error(capsys, cal.main(["--estimator", f, "--rule", "threshold"]), "R: matrix must be")
    for name, (p, needle) in bad.items():
        rc = cal.main(["--estimator", "ekf_l", "--rule", "threshold", "--bags", str(p),
                       "--out", str(tmp_path / "o.yaml")])
        _one_line_error(capsys, rc, needle)
    assert not (tmp_path / "o.yaml").exists()


def test_fdi_calibrate_refuses_evaluation_seeds(tmp_path, capsys):
    """Calibration seeds must stay apart from the evaluation seeds (0 up)."""
    from fdi_ros.tools import calibrate as cal
    rc = cal.main(["--first-seed", "5", "--out", str(tmp_path / "o.yaml")])
    _one_line_error(capsys, rc, "--first-seed: must be >= 1000")
    assert not (tmp_path / "o.yaml").exists()
