"""Scenarios of the actuator benchmark: reference, faults, load and noise of one data set.

A :class:`Scenario` is a plain, serialisable description (it is written into every bag's
metadata topic) of what the simulator does: which plant model, the position reference
sequence, the sensor fault ramp f_s, the current fault step f_a, the unknown load step Q_l,
the noise levels and the seed. ``data_set(n)`` returns the four sets of ACTUATOR.md and
``fault_free()`` their twins (same signals, F_a = F_s = 0, load kept).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np


@dataclass(frozen=True)
class Scenario:
    name: str = "set3"
    model: str = "complex"               # linear | soft | complex
    duration: float = 3.0                # [s]
    T: float = 0.01                      # sample time [s]
    #: position reference: list of (time, level) steps; level holds until the next
    reference: tuple = ((0.0, 0.0), (0.5, 0.05), (1.5, -0.05), (2.5, 0.05))
    # position sensor fault: ramp from 0 at fs_on to F_s at fs_off, zero after
    F_s: float = 0.025
    fs_on: float = 0.7
    fs_off: float = 0.9
    # current fault: step of F_a from fa_on to fa_off
    F_a: float = 2.0
    fa_on: float = 2.7
    fa_off: float = float("inf")
    # unknown load torque: step of Q_l from load_on to load_off
    Q_l: float = 75.0
    load_on: float = 1.2
    load_off: float = 2.3
    # noise standard deviations: motor speed, position, speed demand
    sigma_n: float = 0.0
    sigma_s: float = 0.0
    sigma_d: float = 0.0
    seed: int = 0

    def with_(self, **kw) -> "Scenario":
        return replace(self, **kw)

    def fault_free(self) -> "Scenario":
        return replace(self, name=self.name + "_nofault", F_a=0.0, F_s=0.0)

    @property
    def n_samples(self) -> int:
        return int(round(self.duration / self.T))

    # --- signals -----------------------------------------------------------------
    def s_ref(self, t):
        t = np.asarray(t, float)
        out = np.zeros_like(t)
        for t0, level in self.reference:
            out = np.where(t >= t0 - 1e-12, level, out)
        return out

    def f_s(self, t):
        t = np.asarray(t, float)
        span = max(self.fs_off - self.fs_on, 1e-12)
        ramp = self.F_s * (t - self.fs_on) / span
        return np.where((t >= self.fs_on) & (t <= self.fs_off + 1e-12), ramp, 0.0)

    def f_a(self, t):
        t = np.asarray(t, float)
        return np.where((t >= self.fa_on - 1e-12) & (t < self.fa_off - 1e-12), self.F_a, 0.0)

    def load(self, t):
        t = np.asarray(t, float)
        return np.where((t >= self.load_on - 1e-12) & (t < self.load_off - 1e-12), self.Q_l, 0.0)

    # fault windows used for scoring (onset, end); None if the fault is absent
    def fault_windows(self) -> dict:
        w = {}
        w["position_sensor"] = (self.fs_on, self.fs_off) if self.F_s != 0 else None
        w["actuator_current"] = (self.fa_on, min(self.fa_off, self.duration)) if self.F_a != 0 else None
        return w

    def to_dict(self) -> dict:
        d = asdict(self)
        d["reference"] = [list(r) for r in self.reference]
        if not np.isfinite(d["fa_off"]):
            d["fa_off"] = None
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Scenario":
        d = dict(d)
        if "reference" in d:
            d["reference"] = tuple(tuple(r) for r in d["reference"])
        if d.get("fa_off") is None:
            d["fa_off"] = float("inf")
        return cls(**d)


_NOISE = dict(sigma_n=0.3, sigma_s=0.002, sigma_d=1.0)


def data_set(n: int, seed: int = 0) -> Scenario:
    """The four data sets of ACTUATOR.md (1 linear, 2 soft, 3 and 4 complex with noise)."""
    small = ((0.0, 0.0), (0.5, 0.05), (1.5, -0.05), (2.5, 0.05))
    large = ((0.0, 0.0), (0.5, 0.15), (1.5, -0.15), (2.5, 0.15))
    if n == 1:
        return Scenario(name="set1", model="linear", reference=small, seed=seed)
    if n == 2:
        return Scenario(name="set2", model="soft", reference=small, seed=seed)
    if n == 3:
        return Scenario(name="set3", model="complex", reference=small, seed=seed, **_NOISE)
    if n == 4:
        return Scenario(name="set4", model="complex", reference=large, F_a=5.0, F_s=0.075,
                        seed=seed, **_NOISE)
    raise ValueError(f"data set must be 1, 2, 3 or 4, not {n!r}")


def random_variant(base: Scenario, rng: np.random.Generator, name: str | None = None) -> Scenario:
    """A Monte-Carlo variant of ``base``: other fault sizes and signs, onsets, load and reference.

    Used to test the detector on cases it was not tuned on. Fault windows stay apart so that
    scoring of isolation is unambiguous.
    """
    A = abs(base.reference[1][1]) * rng.uniform(0.6, 1.6)
    t1 = rng.uniform(0.3, 0.6)
    seq = [(0.0, 0.0), (t1, A * rng.choice([-1, 1]))]
    t = t1
    while t < base.duration - 0.8:
        t += rng.uniform(0.6, 1.2)
        seq.append((t, -seq[-1][1] if rng.random() < 0.8 else 0.0))
    fs_on = rng.uniform(0.5, 1.0)
    fa_on = rng.uniform(2.4, 2.8)
    load_on = rng.uniform(1.2, 1.5)
    return replace(
        base,
        name=name or f"{base.name}_var",
        reference=tuple(seq),
        F_s=base.F_s * rng.uniform(0.7, 1.5) * rng.choice([-1, 1]),
        fs_on=fs_on, fs_off=fs_on + rng.uniform(0.15, 0.3),
        F_a=base.F_a * rng.uniform(0.7, 1.5),
        fa_on=fa_on,
        Q_l=base.Q_l * rng.uniform(0.5, 1.5),
        load_on=load_on, load_off=load_on + rng.uniform(0.6, 0.9),
        seed=int(rng.integers(0, 2**31 - 1)),
    )
