"""The worked example of docs/IDENTIFY.md: a simulated actuator that is not the benchmark's.

:data:`EXAMPLE_PLANT` is the complex (hard-limit, backlash, stiction) actuator of
ACTUATOR.md with every physical parameter the identification estimates moved by 30–60 %
from the benchmark's value (heavier load, softer and more damped gear, more friction, a
stronger velocity loop, slower integral action and reference filter), and a motor
constant 20 % lower. ``write_example(outdir)`` simulates what a user would record on it:

- ``ident_1`` … ``ident_4``: four 30 s fault-free recordings (2 min in all) with varied
  motion (random position steps of 0.02–0.15 rad, the larger ones reaching the current
  limit) and a load torque of a different size in each, to identify on;
- ``cal_*``: held-out fault-free 3 s runs of the benchmark's data-set 3 and 4 shapes and
  random variants (other loads and references), to calibrate the detector on;
- ``fault_*``: faulty 3 s runs (data sets 3 and 4 and the same-sign cases) to monitor.

The recordings carry no ground-truth topic (a real drive has none); the faulty runs carry
the scenario metadata so that ``fdi eval`` can score delays and false alarms. Seeds are
fixed: the files are reproducible. Run ``python -m fdi_ros.identification.example DIR``.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..models.actuator import ActuatorParams
from ..sim.actuator_sim import simulate
from ..sim.scenario import Scenario, data_set, random_variant

_B = ActuatorParams()
#: the example actuator (factors against the benchmark in the comments)
EXAMPLE_PLANT = _B.with_(
    Jm=_B.Jm * 1.4,        # ×1.4
    Jl=_B.Jl * 1.5,        # ×1.5
    kg=_B.kg * 0.6,        # ×0.6
    dg=_B.dg * 0.65,       # ×0.65
    bm=_B.bm * 1.6,        # ×1.6
    Qcm=_B.Qcm * 1.4, Qsm=_B.Qsm * 1.4,   # ×1.4
    Qcl=_B.Qcl * 1.5, Qsl=_B.Qsl * 1.5,   # ×1.5
    Kq=_B.Kq * 0.8,        # ×0.8
    Kr=_B.Kr * 1.35,       # ×1.35
    taui=_B.taui * 1.4,    # ×1.4
    tauf=_B.tauf * 1.5,    # ×1.5
)
NOISE = dict(sigma_n=0.3, sigma_s=0.002, sigma_d=1.0)


def motion_scenario(name: str, duration: float, seed: int, load: float) -> Scenario:
    """Varied motion: position steps of random size and sign every 0.6–1.5 s, one load
    step of ``load`` N·m over the middle half, no fault."""
    rng = np.random.default_rng(seed)
    ref, t = [(0.0, 0.0)], 0.5
    while t < duration - 0.3:
        a = rng.uniform(0.02, 0.15) * rng.choice([-1.0, 1.0])
        ref.append((round(t, 2), round(float(a), 4)))
        t += rng.uniform(0.6, 1.5)
    return Scenario(name=name, model="complex", duration=duration, reference=tuple(ref),
                    F_s=0.0, F_a=0.0, Q_l=load, load_on=0.25 * duration, load_off=0.75 * duration,
                    seed=seed, **NOISE)


def identification_scenarios(duration: float = 30.0, n: int = 4, first_seed: int = 500):
    loads = [40.0, -30.0, 75.0, 15.0, -60.0, 55.0]
    return [motion_scenario(f"ident_{i + 1}", duration, first_seed + i, loads[i % len(loads)])
            for i in range(n)]


def calibration_scenarios(first_seed: int = 3000, variants: int = 6):
    out = []
    for s in (3, 4):
        for k in range(2):
            out.append(data_set(s, seed=first_seed + 10 * s + k).fault_free().with_(name=f"cal_set{s}_{k}"))
        for i in range(variants):
            rng = np.random.default_rng([s, first_seed + i, 13])
            out.append(random_variant(data_set(s), rng, name=f"cal_set{s}_var{i}").fault_free()
                       .with_(name=f"cal_set{s}_var{i}"))
    return out


def fault_scenarios(seed: int = 4000):
    out = []
    for s in (3, 4):
        b = data_set(s, seed=seed + s)
        out.append(b.with_(name=f"fault_set{s}"))
        out.append(b.with_(name=f"fault_set{s}_negfa", F_a=-b.F_a))
        out.append(b.with_(name=f"fault_set{s}_negload", Q_l=-b.Q_l))
    return out


def write_recording(path, sim, with_scenario: bool = True):
    """A bag with the measurement and command topics only (no ground truth), as a real
    drive records; the scenario metadata is kept for scoring when ``with_scenario``."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from ..bagio.actuator_bag import JOINT_STATES, JS_TYPE, SCENARIO, SPEED_COMMAND, _typestore, joint_state
    ts = _typestore()
    nan = float("nan")
    with Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c_js = w.add_connection(JOINT_STATES, JS_TYPE, typestore=ts)
        c_cmd = w.add_connection(SPEED_COMMAND, JS_TYPE, typestore=ts)
        c_sc = w.add_connection(SCENARIO, "std_msgs/msg/String", typestore=ts) if with_scenario else None
        String = ts.types["std_msgs/msg/String"]
        for k, t in enumerate(sim.t):
            t_ns = int(round(t * 1e9))
            if k == 0 and c_sc is not None:
                w.write(c_sc, t_ns, ts.serialize_cdr(String(data=json.dumps(sim.scenario.to_dict())),
                                                     "std_msgs/msg/String"))
            m = joint_state(ts, t_ns, "actuator", ["motor", "servo"], [nan, sim.s_m_meas[k]],
                            [sim.n_m_meas[k], nan])
            w.write(c_js, t_ns, ts.serialize_cdr(m, JS_TYPE))
            m = joint_state(ts, t_ns, "actuator", ["motor"], [], [sim.n_ref[k]])
            w.write(c_cmd, t_ns, ts.serialize_cdr(m, JS_TYPE))


#: a second off-benchmark actuator (other directions, 30–60 % off) to check that what is
#: measured on the example is not particular to it; ``seed_offset`` moves every noise seed
SECOND_PLANT = _B.with_(
    Jm=_B.Jm * 0.6, Jl=_B.Jl * 1.4, kg=_B.kg * 1.5, dg=_B.dg * 1.4, bm=_B.bm * 0.5,
    Qcm=_B.Qcm * 0.6, Qsm=_B.Qsm * 0.6, Qcl=_B.Qcl * 0.7, Qsl=_B.Qsl * 0.7,
    Kq=_B.Kq * 1.3, Kr=_B.Kr * 0.65, taui=_B.taui * 0.6, tauf=_B.tauf * 1.4,
)


def write_example(outdir, plant: ActuatorParams = EXAMPLE_PLANT, seed_offset: int = 0) -> list:
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    o = int(seed_offset)
    groups = [(identification_scenarios(first_seed=500 + o), False),
              (calibration_scenarios(first_seed=3000 + o), False),
              (fault_scenarios(seed=4000 + o), True)]
    for scs, keep in groups:
        by_dur: dict = {}
        for s in scs:
            by_dur.setdefault(s.duration, []).append(s)
        for g in by_dur.values():
            for sim in simulate(g, plant):
                p = out / sim.scenario.name
                if p.exists():
                    raise FileExistsError(f"{p} exists; remove it first")
                write_recording(p, sim, with_scenario=keep)
                written.append(p)
    return written


if __name__ == "__main__":
    # python -m fdi_ros.identification.example [DIR [second]]: the example, or the second actuator
    second = len(sys.argv) > 2 and sys.argv[2] == "second"
    for p in write_example(sys.argv[1] if len(sys.argv) > 1 else "bags/example_actuator",
                           SECOND_PLANT if second else EXAMPLE_PLANT, 100 if second else 0):
        print(f"wrote {p}")
