"""Continuous-operation ("shift") scenarios of the actuator benchmark: long runs with random
reference moves, loads that come and go, and intermittent faults that appear and clear.

The four data sets of ACTUATOR.md last 3 s with one load and one episode of each fault; online
monitoring runs for hours. A :class:`ShiftScenario` is a plain, serialisable description of
such a run (it goes into the bag's ``/actuator/scenario`` topic): the plant model and noise of
a base data set (set 3/4: the complex plant with v_n, v_s, v_d), a position reference that
moves every 0.5–3 s to one of {−1, −½, 0, ½, 1}×A, load episodes Q_l (40–110 N·m, 0.5–3 s,
8–15 per 300 s, opposing or, for a configurable fraction, assisting), current-fault episodes
f_a (steps of 1–1.5× the set's F_a lasting 0.3–2 s) and sensor-fault episodes f_s (offsets
of 1–1.5× F_s, either sign, ramped in over 0.2 s, held 0.3–1 s, then removed). Every episode
(kind, onset, end, size, what it overlaps) is ground truth. :func:`draw` makes a scenario
from a seed, :func:`generate` simulates it in memory (the compiled complex plant, no
sub-step grid in memory), :func:`check_seed` keeps calibration seeds (10000–19999) apart
from evaluation seeds (20000 up). docs/CONTINUOUS.md describes the drawing rules.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np

from .scenario import data_set

#: seeds of shift runs used to calibrate thresholds / to evaluate (kept apart, see check_seed)
CALIBRATION_SEEDS = (10000, 19999)
EVALUATION_SEED0 = 20000

FAULTS = ("actuator_current", "position_sensor")
LOAD = "load"
KINDS = FAULTS + (LOAD,)
FAMILIES = ("main", "same_sign")
LEVELS = (-1.0, -0.5, 0.0, 0.5, 1.0)


def check_seed(seed: int, purpose: str) -> int:
    """``seed`` if it belongs to ``purpose`` ('calibration': 10000–19999, 'evaluation':
    20000 up); a ValueError naming the parameter otherwise."""
    seed = int(seed)
    lo, hi = CALIBRATION_SEEDS
    if purpose == "calibration":
        if not lo <= seed <= hi:
            raise ValueError(f"seed {seed}: calibration shift runs use seeds {lo}–{hi} "
                             f"(evaluation seeds start at {EVALUATION_SEED0})")
    elif purpose == "evaluation":
        if seed < EVALUATION_SEED0:
            raise ValueError(f"seed {seed}: evaluation shift runs use seeds >= {EVALUATION_SEED0} "
                             f"({lo}–{hi} are calibration seeds)")
    else:
        raise ValueError(f"purpose must be 'calibration' or 'evaluation', not {purpose!r}")
    return seed


@dataclass(frozen=True)
class Episode:
    """One episode of a fault or of the load: ``kind`` (actuator_current | position_sensor |
    load), ``onset`` and ``end`` [s] (the signal is non-zero on [onset, end)), ``size`` (A,
    rad or N·m, signed), ``ramp`` (s; the sensor offset rises linearly over it) and ``tags``:
    ``load`` (overlaps a load episode), ``move`` (a reference move falls inside it),
    ``same_sign`` (a current fault whose effect has the sign of an overlapping load's, i.e.
    sign(f_a) = −sign(Q_l); an assisting load beside a positive current fault likewise)."""

    kind: str
    onset: float
    end: float
    size: float
    ramp: float = 0.0
    tags: tuple = ()

    def to_dict(self) -> dict:
        d = asdict(self)
        d["tags"] = list(self.tags)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Episode":
        d = dict(d)
        d["tags"] = tuple(d.get("tags", ()))
        return cls(**d)


@dataclass(frozen=True)
class ShiftScenario:
    """A continuous-operation run (see the module docstring). The simulator reads it through
    the same signal methods as :class:`~fdi_ros.sim.scenario.Scenario`."""

    name: str = "shift"
    model: str = "complex"
    duration: float = 300.0
    T: float = 0.01
    base_set: int = 3
    amplitude: float = 0.05
    family: str = "main"
    #: position reference: (time, level) steps, the level holds until the next
    reference: tuple = ((0.0, 0.0),)
    episodes: tuple = ()
    sigma_n: float = 0.0
    sigma_s: float = 0.0
    sigma_d: float = 0.0
    seed: int = 0
    F_a: float = 2.0      # the base set's F_a and F_s: fault sizes are 1–1.5× these
    F_s: float = 0.025
    kind: str = field(default="shift", repr=False)   # marks a shift scenario in a bag's JSON

    @property
    def n_samples(self) -> int:
        return int(round(self.duration / self.T))

    def of_kind(self, kind: str) -> list:
        return [e for e in self.episodes if e.kind == kind]

    # --- signals (as Scenario's: a step applies from t >= onset - 1e-12) ----------------
    def s_ref(self, t):
        t = np.asarray(t, float)
        times = np.array([r[0] for r in self.reference], float)
        levels = np.array([r[1] for r in self.reference], float)
        i = np.searchsorted(times - 1e-12, t, side="right") - 1
        return np.where(i >= 0, levels[np.clip(i, 0, None)], 0.0)

    def _steps(self, kind, t):
        t = np.asarray(t, float)
        out = np.zeros_like(t)
        for e in self.of_kind(kind):
            on = (t >= e.onset - 1e-12) & (t < e.end - 1e-12)
            out = np.where(on, e.size, out)
        return out

    def f_a(self, t):
        return self._steps("actuator_current", t)

    def load(self, t):
        return self._steps(LOAD, t)

    def f_s(self, t):
        t = np.asarray(t, float)
        out = np.zeros_like(t)
        for e in self.of_kind("position_sensor"):
            on = (t >= e.onset - 1e-12) & (t < e.end - 1e-12)
            frac = np.clip((t - e.onset) / e.ramp, 0.0, 1.0) if e.ramp > 0 else 1.0
            out = np.where(on, e.size * frac, out)
        return out

    def breakpoints(self, kind: str):
        """(times, values) of a piecewise-constant signal (f_a or the load): the value from
        each time on, evaluated with the signal method itself so both agree exactly."""
        eps = self.of_kind(kind)
        bt = np.array(sorted({e.onset for e in eps} | {e.end for e in eps}), float)
        if not bt.size:
            return np.zeros(1), np.zeros(1)
        return bt, (self.f_a(bt) if kind == "actuator_current" else self.load(bt))

    # --- ground truth ------------------------------------------------------------------
    def fault_episodes(self) -> dict:
        """kind -> list of episode dicts (onset, end, size, ramp, tags), loads included."""
        return {k: [e.to_dict() for e in self.of_kind(k)] for k in KINDS}

    def fault_windows(self) -> dict:
        """The first episode of each fault as (onset, end), for code that expects one window
        per fault (plots); scoring uses :meth:`fault_episodes`."""
        out = {}
        for f in FAULTS:
            eps = self.of_kind(f)
            out[f] = (eps[0].onset, eps[0].end) if eps else None
        return out

    def moves(self) -> list:
        """Times of the reference moves (after t = 0)."""
        return [float(r[0]) for r in self.reference[1:]]

    def to_dict(self) -> dict:
        d = asdict(self)
        d["reference"] = [list(r) for r in self.reference]
        d["episodes"] = [e.to_dict() for e in self.episodes]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ShiftScenario":
        d = dict(d)
        if d.get("kind") != "shift":
            raise ValueError("not a shift scenario (no kind: shift)")
        d["reference"] = tuple(tuple(r) for r in d.get("reference", ((0.0, 0.0),)))
        d["episodes"] = tuple(Episode.from_dict(e) for e in d.get("episodes", ()))
        return cls(**d)


def _count(rng, lo: int, hi: int, duration: float) -> int:
    """An integer drawn from lo..hi per 300 s, scaled with the duration (rounded; at least
    one when hi > 0, so that short runs still have an episode of each kind)."""
    n = int(round(rng.integers(lo, hi + 1) * duration / 300.0))
    return max(n, 1) if hi > 0 else 0


def _free(onset, end, taken, gap):
    return all(end + gap <= a or onset >= b + gap for a, b in taken)


def draw(base_set: int = 3, seed: int = EVALUATION_SEED0, duration: float = 300.0,
         amplitude: float | None = None, family: str = "main",
         assist_fraction: float | None = None, negative_fa_fraction: float | None = None,
         purpose: str | None = "evaluation", name: str | None = None,
         n_loads: tuple = (8, 15), n_current: tuple = (4, 7), n_sensor: tuple = (4, 7),
         overlap_load: float | None = None, overlap_move: float = 0.25) -> ShiftScenario:
    """A shift scenario on the plant and noise of data set ``base_set`` (1–4), drawn from
    ``seed`` (checked against ``purpose`` unless None; see :func:`check_seed`).

    ``amplitude``: A [rad] (default the set's: 0.05 for 1–3, 0.15 for 4); fault sizes follow
    the set's F_a, F_s. ``family``: ``main`` (opposing loads, positive current faults by
    default) or ``same_sign`` (half the loads assisting, half the current faults negative,
    most current faults beside a load). ``assist_fraction``/``negative_fa_fraction`` override
    the family's fractions. ``n_*``: ranges of episode counts per 300 s (scaled with the
    duration). ``overlap_load``/``overlap_move``: probabilities that a fault episode is placed
    to start during a load (default 0.35, same_sign 0.7) or at a reference move. Fault
    episodes (of either fault) keep 1 s apart and start after 2 s; an episode that cannot be
    placed after 500 draws is left out (only in runs too short for the counts).
    """
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {FAMILIES}, not {family!r}")
    if not (np.isfinite(duration) and duration >= 5.0):
        raise ValueError(f"duration must be a number of seconds >= 5, got {duration!r}")
    if purpose is not None:
        check_seed(seed, purpose)
    base = data_set(base_set)
    A = float(abs(base.reference[1][1]) if amplitude is None else amplitude)
    if not (np.isfinite(A) and 0 < A <= 0.4):
        raise ValueError(f"amplitude must be in (0, 0.4] rad (end stops at 0.5 rad), got {amplitude!r}")
    same = family == "same_sign"
    p_assist = (0.5 if same else 0.0) if assist_fraction is None else float(assist_fraction)
    p_negfa = (0.5 if same else 0.0) if negative_fa_fraction is None else float(negative_fa_fraction)
    p_load = (0.7 if same else 0.35) if overlap_load is None else float(overlap_load)
    for nm, p in (("assist_fraction", p_assist), ("negative_fa_fraction", p_negfa),
                  ("overlap_load", p_load), ("overlap_move", overlap_move)):
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"{nm} must be a fraction in [0, 1], got {p}")
    rng = np.random.default_rng([int(seed), 15, int(base_set)])

    # reference: moves every 0.5–3 s to another level of {−1, −½, 0, ½, 1}×A
    ref = [(0.0, 0.0)]
    t = rng.uniform(0.5, 3.0)
    while t < duration:
        level = ref[-1][1]
        choices = [A * c for c in LEVELS if abs(A * c - level) > 1e-12]
        ref.append((round(float(t), 4), float(choices[rng.integers(len(choices))])))
        t += rng.uniform(0.5, 3.0)
    moves = np.array([r[0] for r in ref[1:]])

    # loads: 40–110 N·m, 0.5–3 s, apart from each other by >= 0.5 s
    loads = []
    for _ in range(_count(rng, *n_loads, duration)):
        for _try in range(500):
            d = rng.uniform(0.5, 3.0)
            on = rng.uniform(1.0, duration - d - 0.5)
            if _free(on, on + d, [(e.onset, e.end) for e in loads], 0.5):
                sign = -1.0 if rng.random() < p_assist else 1.0
                loads.append(Episode(LOAD, round(float(on), 4), round(float(on + d), 4),
                                     round(float(sign * rng.uniform(40.0, 110.0)), 3)))
                break
    loads.sort(key=lambda e: e.onset)

    faults = []
    plan = ["actuator_current"] * _count(rng, *n_current, duration) + \
           ["position_sensor"] * _count(rng, *n_sensor, duration)
    rng.shuffle(plan)
    for kind in plan:
        for _try in range(500):
            if kind == "actuator_current":
                d, ramp = rng.uniform(0.3, 2.0), 0.0
                size = base.F_a * rng.uniform(1.0, 1.5) * (-1.0 if rng.random() < p_negfa else 1.0)
            else:
                ramp = 0.2
                d = ramp + rng.uniform(0.3, 1.0)
                size = base.F_s * rng.uniform(1.0, 1.5) * (1.0 if rng.random() < 0.5 else -1.0)
            u = rng.random()
            if u < p_load and loads:
                ld = loads[rng.integers(len(loads))]
                on = rng.uniform(ld.onset + 0.05, max(ld.end - 0.05, ld.onset + 0.06))
            elif u < p_load + overlap_move and moves.size:
                on = moves[rng.integers(moves.size)] + rng.uniform(-0.3 * d, 0.05)
            else:
                on = rng.uniform(2.0, duration - d - 1.0)
            if on < 2.0 or on + d > duration - 1.0:
                continue
            if _free(on, on + d, [(e.onset, e.end) for e in faults], 1.0):
                faults.append(Episode(kind, round(float(on), 4), round(float(on + d), 4),
                                      round(float(size), 5), float(ramp)))
                break
    faults.sort(key=lambda e: e.onset)

    def tagged(e):
        tags = []
        over = [ld for ld in loads if ld.onset < e.end and e.onset < ld.end]
        if over and e.kind != LOAD:
            tags.append("load")
            if e.kind == "actuator_current" and any(np.sign(e.size) == -np.sign(ld.size) for ld in over):
                tags.append("same_sign")
        if e.kind == LOAD:
            if any(f.onset < e.end and e.onset < f.end for f in faults):
                tags.append("fault")
            if e.size < 0:
                tags.append("assisting")
        if np.any((moves >= e.onset) & (moves < e.end)):
            tags.append("move")
        return replace(e, tags=tuple(tags))

    eps = tuple(sorted((tagged(e) for e in loads + faults), key=lambda e: (e.onset, e.kind)))
    nm = name or f"shift_set{base_set}_A{A:g}_{family}_s{seed}"
    return ShiftScenario(name=nm, model=base.model, duration=float(duration), T=base.T,
                         base_set=int(base_set), amplitude=A, family=family, reference=tuple(ref),
                         episodes=eps, sigma_n=base.sigma_n, sigma_s=base.sigma_s,
                         sigma_d=base.sigma_d, seed=int(seed), F_a=base.F_a, F_s=base.F_s)


def simulate_shift(sc: ShiftScenario, params=None, backend: str = "auto"):
    """Simulate a :class:`ShiftScenario`; a :class:`~fdi_ros.sim.actuator_sim.SimResult`
    whose ``scenario`` is ``sc`` (episodes: ``sc.episodes``). The complex plant runs in the
    compiled loop with f_a and Q_l as piecewise-constant signals; the other models (or
    ``backend='numpy'``) use :func:`actuator_sim.simulate`, which gives the same data."""
    from . import complex_jit
    from .actuator_sim import SimResult, simulate
    from ..models.actuator import ActuatorParams, make_model

    if backend not in ("auto", "numpy", "numba"):
        raise ValueError(f"simulation backend must be 'auto', 'numpy' or 'numba', not {backend!r}")
    use_jit = sc.model == "complex" and (backend == "numba" or (backend == "auto" and complex_jit.available()))
    if not use_jit:
        if backend == "numba" and sc.model == "complex":
            raise ValueError("simulation backend 'numba' requested but numba is not installed")
        return simulate([sc], params=params, backend="numpy")[0]
    q = params or ActuatorParams()
    if abs(sc.T - q.T) > 1e-12:
        q = q.with_(T=sc.T)
    model = make_model("complex", q)
    from .actuator_sim import _substeps
    nsub = _substeps("complex")
    K, T = sc.n_samples, sc.T
    rng = np.random.default_rng(sc.seed)     # the noise as actuator_sim.simulate draws it
    v_n = sc.sigma_n * rng.standard_normal(K)
    v_s = sc.sigma_s * rng.standard_normal(K)
    v_d = sc.sigma_d * rng.standard_normal(K)
    tk = np.arange(K) * T
    s_ref = sc.s_ref(tk)
    f_s = sc.f_s(tk)
    fa_t, fa_v = sc.breakpoints("actuator_current")
    ql_t, ql_v = sc.breakpoints(LOAD)
    out = {k: np.zeros(K) for k in ("n_m", "s_m", "n_ref", "f_a", "Q_l")}
    xs = np.zeros((K, 6))
    c = complex_jit.param_array(q, model)
    complex_jit.run_complex_pw(c, T / q.Tip, T, T / nsub, nsub, s_ref, f_s, v_n, v_s, v_d,
                               fa_t, fa_v, ql_t, ql_v, out["n_m"], out["s_m"], out["n_ref"],
                               out["f_a"], out["Q_l"], xs)
    return SimResult(scenario=sc, t=tk, n_m_meas=out["n_m"], s_m_meas=out["s_m"],
                     n_ref=out["n_ref"], x_true=xs, f_a=out["f_a"], f_s=f_s, Q_l=out["Q_l"])


def generate(base_set: int = 3, seed: int = EVALUATION_SEED0, duration: float = 300.0, **kw):
    """In-memory API: :func:`draw` a scenario (same keywords) and simulate it. Returns the
    :class:`SimResult` (arrays ``t, n_m_meas, s_m_meas, n_ref, x_true, f_a, f_s, Q_l``;
    ``.scenario.episodes`` / ``.scenario.fault_episodes()`` the ground truth). No disk."""
    backend = kw.pop("backend", "auto")
    return simulate_shift(draw(base_set, seed, duration, **kw), backend=backend)


def evaluation_plan(runs: int, seed0: int = EVALUATION_SEED0, sets=(3, 4), duration: float = 300.0,
                    family: str = "main", purpose: str = "evaluation", **kw) -> list:
    """``runs`` scenarios alternating over ``sets`` (seeds seed0, seed0+1, …), the benchmark's
    default: sets 3 and 4 (A = 0.05 and 0.15 rad)."""
    return [draw(sets[i % len(sets)], seed0 + i, duration, family=family, purpose=purpose, **kw)
            for i in range(runs)]
