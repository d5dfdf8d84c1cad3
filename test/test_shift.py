"""Continuous-operation scenarios (fdi_ros.sim.shift, fdi make-bags --shift): the drawing rules
of docs/CONTINUOUS.md (reference moves, loads, intermittent faults with onsets and ends,
overlaps), the same-sign family, the calibration/evaluation seed split, the compiled
piecewise-constant simulation against the sub-step-grid loop (which test_sim_jit pins to
NumPy), the ground truth in the simulation and in a bag, and fdi eval's episode output."""
from __future__ import annotations

import json

import numpy as np
import pytest

from fdi_ros.sim import shift
from fdi_ros.sim.scenario import data_set


@pytest.mark.parametrize("n", [3, 4])
def test_drawing_rules_300s(n):
    base = data_set(n)
    A = abs(base.reference[1][1])
    for seed in (20000, 20001, 20002):
        sc = shift.draw(n, seed, 300.0)
        assert sc.amplitude == A and sc.model == "complex" and sc.sigma_d == 1.0
        times = np.array([r[0] for r in sc.reference])
        levels = np.array([r[1] for r in sc.reference])
        gaps = np.diff(times)
        assert gaps[0] >= 0.5 and gaps.min() >= 0.5 - 1e-3 and gaps.max() <= 3.0 + 1e-3
        assert np.all(np.abs(np.diff(levels)) > 1e-9)               # every move changes the level
        assert set(np.round(levels / A, 9)) <= {-1.0, -0.5, 0.0, 0.5, 1.0}
        loads, cur, sen = (sc.of_kind(k) for k in ("load", "actuator_current", "position_sensor"))
        assert 8 <= len(loads) <= 15
        for e in loads:
            assert 40 <= e.size <= 110 and 0.5 - 1e-3 <= e.end - e.onset <= 3.0 + 1e-3
        assert 4 <= len(cur) <= 7 and 4 <= len(sen) <= 7
        for e in cur:
            assert base.F_a <= e.size <= 1.5 * base.F_a + 1e-9
            assert 0.3 - 1e-3 <= e.end - e.onset <= 2.0 + 1e-3
        for e in sen:
            assert base.F_s - 1e-9 <= abs(e.size) <= 1.5 * base.F_s + 1e-9 and e.ramp == 0.2
            assert 0.5 - 1e-3 <= e.end - e.onset <= 1.2 + 1e-3
        faults = sorted(cur + sen, key=lambda e: e.onset)
        assert all(b.onset - a.end >= 1.0 - 1e-3 for a, b in zip(faults, faults[1:]))
        assert all(2.0 <= e.onset and e.end <= 299.0 for e in faults)
        # loads never overlap each other
        assert all(b.onset - a.end >= 0.5 - 1e-3 for a, b in zip(loads, loads[1:]))
    # over a few runs, faults overlap loads and reference moves, and both signs of f_s occur
    eps = [e for s in range(20000, 20004) for e in shift.draw(n, s, 300.0).episodes if e.kind != "load"]
    assert sum("load" in e.tags for e in eps) >= 5
    assert sum("move" in e.tags for e in eps) >= 5
    fs = [e.size for e in eps if e.kind == "position_sensor"]
    assert min(fs) < 0 < max(fs)


def test_duration_scaling_amplitude_and_determinism():
    a, b = shift.draw(3, 20005, 60.0), shift.draw(3, 20005, 60.0)
    assert a == b and a.to_dict() == b.to_dict()
    assert shift.ShiftScenario.from_dict(json.loads(json.dumps(a.to_dict()))) == a
    assert 1 <= len(a.of_kind("actuator_current")) and 1 <= len(a.of_kind("position_sensor"))
    long = shift.draw(3, 20005, 1200.0)
    assert 32 <= len(long.of_kind("load")) <= 60
    assert shift.draw(3, 20005, 60.0, amplitude=0.15).amplitude == 0.15
    for kw, what in ((dict(duration=2.0), "duration"), (dict(amplitude=0.6), "amplitude"),
                     (dict(family="mixed"), "family"), (dict(assist_fraction=1.5), "assist_fraction")):
        args = dict(duration=60.0) | kw
        with pytest.raises(ValueError, match=what):
            shift.draw(3, 20000, **args)


def test_same_sign_family():
    eps = [e for s in range(20000, 20004) for e in shift.draw(3, s, 300.0, family="same_sign").episodes]
    loads = [e for e in eps if e.kind == "load"]
    cur = [e for e in eps if e.kind == "actuator_current"]
    assert any(e.size < 0 for e in loads) and any(e.size > 0 for e in loads)
    assert all("assisting" in e.tags for e in loads if e.size < 0)
    assert any(e.size < 0 and "load" in e.tags for e in cur)
    assert sum("same_sign" in e.tags for e in cur) >= 3
    # the main family: opposing loads and positive current faults only
    main = [e for s in range(20000, 20004) for e in shift.draw(3, s, 300.0).episodes]
    assert all(e.size > 0 for e in main if e.kind in ("load", "actuator_current"))


def test_seed_split():
    assert shift.check_seed(10000, "calibration") == 10000
    assert shift.check_seed(20000, "evaluation") == 20000
    for seed, purpose in ((20000, "calibration"), (9999, "calibration"), (19999, "evaluation"),
                          (0, "evaluation")):
        with pytest.raises(ValueError, match="seed"):
            shift.check_seed(seed, purpose)
    with pytest.raises(ValueError, match="evaluation"):
        shift.draw(3, 12345, 60.0)                      # evaluation is the default purpose
    assert shift.draw(3, 12345, 60.0, purpose="calibration").seed == 12345


def test_compiled_piecewise_simulation_equals_substep_grid_loop():
    pytest.importorskip("numba")
    from fdi_ros.sim.actuator_sim import simulate
    for n, fam in ((3, "main"), (4, "same_sign")):
        sc = shift.draw(n, 20010, 30.0, family=fam)
        a = shift.simulate_shift(sc)
        b = simulate([sc], backend="numba")[0]          # (K, nsub) grid, == NumPy (test_sim_jit)
        for f in ("n_m_meas", "s_m_meas", "n_ref", "x_true", "f_a", "f_s", "Q_l"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f"set {n}: {f}")
        # ground truth: f_a, Q_l and f_s are non-zero exactly inside their episodes
        for kind, sig in (("actuator_current", a.f_a), ("load", a.Q_l), ("position_sensor", a.f_s)):
            inside = np.zeros(a.t.size, bool)
            starts = np.zeros(a.t.size, bool)
            for e in sc.of_kind(kind):
                inside |= (a.t >= e.onset - 1e-12) & (a.t < e.end - 1e-12)
                starts |= np.abs(a.t - e.onset) < 1e-9          # a ramp is 0 at its first instant
                k = np.flatnonzero((a.t >= e.onset + e.ramp) & (a.t < e.end - 1e-12))
                np.testing.assert_allclose(sig[k], e.size)
            assert np.all((sig != 0) <= inside) and np.all((inside & ~starts) <= (sig != 0)), kind
        assert np.all(np.isfinite(a.x_true)) and np.abs(a.x_true[:, 5]).max() < 0.5


def test_generate_is_the_in_memory_api():
    pytest.importorskip("numba")
    sim = shift.generate(4, 20011, 20.0)
    assert sim.t.size == 2000 and sim.scenario.seed == 20011
    eps = sim.scenario.fault_episodes()
    assert set(eps) == {"actuator_current", "position_sensor", "load"}
    assert all({"onset", "end", "size", "tags"} <= set(e) for v in eps.values() for e in v)


def test_bag_round_trip_and_fdi_eval_episodes(tmp_path):
    pytest.importorskip("numba")
    from fdi_ros.bagio.actuator_bag import fault_episodes, read_actuator_bag
    from fdi_ros.tools import eval as fdi_eval
    from fdi_ros.tools import make_bags
    out = tmp_path / "bags"
    assert make_bags.main(["--shift", "--sets", "3", "--duration", "20", "--out", str(out), "--jobs", "1"]) == 0
    bag = out / "shift_set3_A0.05_main_s20000"
    data = read_actuator_bag(bag)
    sc = shift.draw(3, 20000, 20.0)
    assert fault_episodes(data) == sc.fault_episodes()
    assert data.fault_windows()["actuator_current"] == (sc.of_kind("actuator_current")[0].onset,
                                                       sc.of_kind("actuator_current")[0].end)
    # without the scenario topic the episodes come from the ground-truth topic (sample grid)
    data.scenario = None
    from_truth = fault_episodes(data)
    for kind, eps in sc.fault_episodes().items():
        assert len(from_truth[kind]) == len(eps)
        for a, b in zip(from_truth[kind], eps):
            assert b["onset"] <= a["onset"] < b["onset"] + 0.01 + 1e-9
            assert b["end"] <= a["end"] < b["end"] + 0.01 + 1e-9
    # the evaluation seeds are refused for calibration and vice versa
    assert make_bags.main(["--shift", "--sets", "3", "--duration", "20", "--out", str(out),
                           "--purpose", "calibration", "--first-seed", "20000"]) == 2
    assert make_bags.main(["--shift", "--sets", "3", "--duration", "20", "--out", str(out),
                           "--first-seed", "100"]) == 2
    js = tmp_path / "eval.json"
    assert fdi_eval.main([str(bag), "set3", "--json", str(js), "--jobs", "1"]) == 0
    d = json.loads(js.read_text())
    r = d["bags"][str(bag)]
    assert "alarms" in r["faults"]["actuator_current"]
    e = r["episodes"]["actuator_current"]
    assert e["n_episodes"] == len(sc.of_kind("actuator_current"))
    assert {"false_alarm_samples", "false_alarm_episodes_per_hour", "episodes"} <= set(e)
    s = d["episode_summary"]["actuator_current"]
    assert s["episodes"] == e["n_episodes"] + 1                # + set3's current fault
    assert s["hours"] == pytest.approx((20.0 + 3.0) / 3600)
    # the legacy fields of a 3 s data set are unchanged by the episode scoring
    assert d["bags"]["set3"]["faults"]["actuator_current"]["false_alarm_samples"] == 0
    # several bags on two processes: the same results
    js2 = tmp_path / "eval2.json"
    assert fdi_eval.main([str(bag), "set3", "--json", str(js2), "--jobs", "2"]) == 0
    assert json.loads(js2.read_text()) == d


def test_malformed_shift_scenario_is_a_bag_error():
    from types import SimpleNamespace

    from fdi_ros.bagio.actuator_bag import BagError, fault_episodes
    d = shift.draw(3, 20000, 20.0).to_dict()
    d["episodes"][0].pop("onset")
    data = SimpleNamespace(path="x", scenario=d, truth={}, t=np.zeros(3))
    with pytest.raises(BagError, match="malformed shift scenario"):
        fault_episodes(data)
