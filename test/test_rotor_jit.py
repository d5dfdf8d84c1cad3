"""The compiled rotor backend (``fdi_ros.estimation.backends.rotor_numba``, ``backend: numba``)
equals the NumPy backend: over the three shipped rotor bags (the shipped preset: 48 states with the
bearing parameters, θ bounds, Van Loan Qd) z, σ and the innovation of every sample agree to
1e-9 of each component's range over the run, NIS and S to 1e-9·(1 + |·|); also with samples
lost (gaps: another Δt, the chained Qd, other grid cells), with an active θ bound (the
projection), and on the plain rotor model without bearing parameters."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba")

from fdi_ros.bagio.rotor_bag import read_rotor_bag  # noqa: E402
from fdi_ros.estimation.backends.numpy_backend import NumpyBackend  # noqa: E402
from fdi_ros.estimation.backends.rotor_numba import RotorNumba  # noqa: E402
from fdi_ros.estimation.config import EKFConfig  # noqa: E402
from fdi_ros.estimation.ekf import ParameterEKF  # noqa: E402
from fdi_ros.paramfile import bag_path, config_path, load_params  # noqa: E402

TOL = 1e-9
BAGS = ("rotor_bearing_drop", "rotor_unbalance_change", "rotor_measured")


def _cfg(**kw):
    d = load_params(config_path("rotor"), "estimator")
    d.update(kw)
    return EKFConfig.from_dict(d)


def _data(name):
    try:
        return read_rotor_bag(bag_path(name))
    except FileNotFoundError:
        pytest.skip(f"rotor bag {name} not present (run 'fdi rotor make-bags')")


def _run(ekf, t, Y, U):
    ekf.reset()
    rs = [ekf.step(float(t[k]), Y[k], U[k]) for k in range(len(t))]
    return {"z": np.array([r.z for r in rs]), "sigma": np.array([r.sigma for r in rs]),
            "innovation": np.array([r.innovation for r in rs]),
            "S": np.array([r.S.ravel() for r in rs]), "nis": np.array([r.nis for r in rs])}


def _assert_same(a, b, what):
    for k in ("z", "sigma", "innovation"):
        x, y = a[k], b[k]
        scale = np.maximum(np.abs(x).max(axis=0), 1e-300)
        err = (np.abs(x - y) / scale).max()
        assert err <= TOL, f"{what}: {k} differs by {err:.3g} of its range"
    for k in ("S", "nis"):
        err = (np.abs(a[k] - b[k]) / (1 + np.abs(a[k]))).max()
        assert err <= TOL, f"{what}: {k} differs by {err:.3g}"


def _pair(cfg):
    plain = ParameterEKF(dataclasses.replace(cfg, backend="numpy"))
    fast = ParameterEKF(dataclasses.replace(cfg, backend="numba"))
    assert type(plain.backend) is NumpyBackend and type(fast.backend) is RotorNumba
    return plain, fast


@pytest.mark.parametrize("name", BAGS)
def test_compiled_equals_plain_on_rotor_bags(name):
    d = _data(name)
    plain, fast = _pair(_cfg())
    _assert_same(_run(plain, d.t, d.y, d.u), _run(fast, d.t, d.y, d.u), name)


def test_compiled_equals_plain_with_lost_samples():
    d = _data("rotor_bearing_drop")
    keep = np.ones(len(d.t), bool)
    rng = np.random.default_rng(3)
    for s in rng.choice(len(d.t) - 40, 30, replace=False) + 20:
        keep[s:s + rng.integers(1, 9)] = False
    plain, fast = _pair(_cfg())
    _assert_same(_run(plain, d.t[keep], d.y[keep], d.u[keep]),
                 _run(fast, d.t[keep], d.y[keep], d.u[keep]), "lossy")


def test_compiled_equals_plain_with_active_bound():
    d = _data("rotor_bearing_drop")
    # kb_n10 falls to about -0.7 after the drop: a bound at -0.3 is hit and projected on
    cfg = _cfg(theta_min=[-1.0, -1.0, -0.9, -0.3])
    plain, fast = _pair(cfg)
    a, b = _run(plain, d.t, d.y, d.u), _run(fast, d.t, d.y, d.u)
    assert np.isclose(a["z"][-1, -1], -0.3), a["z"][-1, -1]
    _assert_same(a, b, "bound")


def test_compiled_equals_plain_without_bearing_params():
    d = _data("rotor_unbalance_change")
    d_cfg = load_params(config_path("rotor"), "estimator")
    del d_cfg["plant.bearing_params"], d_cfg["theta_min"], d_cfg["theta_max"]
    d_cfg.update(estimate=["theta_c", "theta_s"], Q2=d_cfg["Q2"][:2], P0=d_cfg["P0"][:-2],
                 theta0=[0.0, 0.0], theta_decay=[0.0, 0.0])
    cfg = EKFConfig.from_dict(d_cfg)
    plain, fast = _pair(cfg)
    _assert_same(_run(plain, d.t, d.y, d.u), _run(fast, d.t, d.y, d.u), "no kb")


def test_shipped_preset_uses_the_compiled_step():
    ekf = ParameterEKF(_cfg())
    assert type(ekf.backend) is RotorNumba
