"""The compiled complex-model simulation (``simulate(..., backend="numba")``, what
``fdi make-bags`` and ``fdi eval --monte-carlo`` use when numba is installed) gives the NumPy
simulator's data: data sets 3 and 4, their fault-free twins and random variants (other
faults, loads, references, end stops not excluded), every output sample by sample. Measured
difference: none (bit-identical); asserted to 1e-12 of each signal's range so that a future
compiler's last-bit differences would not fail it while any modelling difference would.
The shipped bags are regenerated and compared in ``test_shipped_bags_unchanged``."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from fdi_ros.sim.actuator_sim import simulate  # noqa: E402
from fdi_ros.sim.scenario import data_set, random_variant  # noqa: E402

FIELDS = ("n_m_meas", "s_m_meas", "n_ref", "x_true", "f_a", "f_s", "Q_l")


def _same(a, b, what):
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        scale = max(float(np.abs(x).max()), 1e-300)
        err = float(np.abs(x - y).max()) / scale
        assert err <= 1e-12, f"{what}: {f} differs by {err:.3g} of its range"


def test_compiled_complex_simulation_equals_numpy():
    scs = [data_set(3, seed=0), data_set(4, seed=0), data_set(4, seed=7).fault_free()]
    rng = np.random.default_rng(3)
    scs += [random_variant(data_set(n, seed=s), rng) for n in (3, 4) for s in (1, 2)]
    for s in scs:
        _same(simulate(s, backend="numpy"), simulate(s, backend="numba"), s.name)
    # a batch gives each seed's own run (batch independence of the compiled loop)
    batch = simulate(scs[:3], backend="numba")
    for s, r in zip(scs[:3], batch):
        _same(simulate(s, backend="numpy"), r, s.name + " in a batch")


def test_simulation_backend_option():
    with pytest.raises(ValueError, match="backend"):
        simulate(data_set(3), backend="fortran")
    # the smooth models have no compiled loop: numba/auto run the NumPy code unchanged
    a, b = simulate(data_set(2), backend="numpy"), simulate(data_set(2), backend="numba")
    np.testing.assert_array_equal(a.s_m_meas, b.s_m_meas)


def test_shipped_bags_unchanged(tmp_path):
    """``fdi make-bags`` (compiled simulation when numba is installed) regenerates the shipped
    complex-model bags byte for byte."""
    from fdi_ros.paramfile import bag_path
    from fdi_ros.tools import make_bags
    assert make_bags.main(["--out", str(tmp_path), "--sets", "3,4"]) == 0
    for name in ("set3", "set3_nofault", "set4", "set4_nofault"):
        shipped = sorted(p for p in bag_path(name).iterdir() if p.suffix == ".mcap")
        assert shipped, name
        for p in shipped:
            assert (tmp_path / name / p.name).read_bytes() == p.read_bytes(), f"{name}/{p.name} changed"
