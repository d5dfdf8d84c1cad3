"""Fault-free recordings prepared for identification: checked, uniformly sampled segments.

``load_recordings(paths)`` reads bags of the actuator interface
(:func:`fdi_ros.bagio.actuator_bag.read_actuator_bag`), or a robot's bags through a
:class:`~.topics.TopicMap` (``topics=``, :func:`.topics.read_mapped_bag`), and returns one
:class:`Segment` per bag with ``y = [n_m, s_m/α]`` and the speed command n_ref. Samples
before the first command of a robot's recording are left out (a note says how many). Identification assumes a
constant sample time T and no faults, so every problem that would silently bias the fit is
an :class:`IdentificationError` naming the bag and the reason: too short, non-finite
samples, irregular stamps, sample times that differ between bags, or ground truth showing
a fault (synthetic bags).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bagio.actuator_bag import BagError, read_actuator_bag


class IdentificationError(ValueError):
    """The data or the options cannot give a sound identification (message says why)."""


@dataclass
class Segment:
    name: str
    T: float
    y: np.ndarray        # (K, 2): measured motor speed n_m [rad/s], position s_m/α [rad]
    u: np.ndarray        # (K,): speed command n_ref [rad/s], held until the next sample

    @property
    def duration(self) -> float:
        return len(self.u) * self.T


MIN_SAMPLES = 200


def segment_from_arrays(name, t, n_m, s_m, n_ref, alpha: float) -> Segment:
    t = np.asarray(t, float)
    n_m, s_m, n_ref = (np.asarray(v, float) for v in (n_m, s_m, n_ref))
    if not (t.shape == n_m.shape == s_m.shape == n_ref.shape) or t.ndim != 1:
        raise IdentificationError(f"{name}: time, speed, position and command differ in length")
    if len(t) < MIN_SAMPLES:
        raise IdentificationError(f"{name}: {len(t)} samples, at least {MIN_SAMPLES} needed")
    bad = ~(np.isfinite(n_m) & np.isfinite(s_m) & np.isfinite(n_ref) & np.isfinite(t))
    if bad.any():
        raise IdentificationError(f"{name}: {int(bad.sum())} samples with NaN/inf (first at "
                                  f"{float(t[np.argmax(bad)]):.3f} s); cut the recording or repair it")
    d = np.diff(t)
    T = float(np.median(d))
    if not T > 0 or np.any(np.abs(d - T) > 0.05 * T):
        k = int(np.argmax(np.abs(d - T)))
        raise IdentificationError(f"{name}: sample times are not uniform (median {T:.6g} s, "
                                  f"{d[k]:.6g} s at {t[k]:.3f} s); identification needs a "
                                  f"constant sample time")
    return Segment(name=str(name), T=T, y=np.ascontiguousarray(np.stack([n_m, s_m / alpha], 1)),
                   u=np.ascontiguousarray(n_ref))


def load_recordings(paths, alpha: float = 0.978, topics=None, log=None) -> list[Segment]:
    """Read and check fault-free bags (see module docstring); ``topics``: a
    :class:`~.topics.TopicMap` for bags recorded off a robot (None: the bag interface);
    ``log``: where notes go (a callable taking a line)."""
    from .topics import first_command, read_mapped_bag

    if not paths:
        raise IdentificationError("no recordings given")
    segs = []
    for p in paths:
        try:
            d = read_actuator_bag(p) if topics is None else read_mapped_bag(p, topics)
        except (BagError, FileNotFoundError) as e:
            raise IdentificationError(str(e)) from None
        if topics is not None:
            if getattr(d, "problem", None):
                raise IdentificationError(f"{p}: {d.unusable} measurement(s) are not "
                                          f"usable (first: {d.problem}); {topics.describe()}")
            k = first_command(d)
            if k == len(d.t):
                raise IdentificationError(f"{p}: no usable speed command ({topics.describe()})")
            if k:
                if log:
                    log(f"note: {p}: the first {k} samples ({d.t[k]:.3f} s) precede the first "
                        f"command and are left out")
                d.t, d.n_m, d.s_m, d.n_ref = (v[k:] for v in (d.t - d.t[k], d.n_m, d.s_m, d.n_ref))
        for key in ("f_a", "f_s"):
            v = d.truth.get(key)
            if v is not None and np.any(np.abs(np.nan_to_num(v)) > 0):
                raise IdentificationError(f"{p}: the bag's ground truth shows a fault ({key} != 0); "
                                          f"identification needs fault-free recordings")
        segs.append(segment_from_arrays(str(p), d.t, d.n_m, d.s_m, d.n_ref, alpha))
    Ts = {round(s.T, 9) for s in segs}
    if len(Ts) > 1:
        raise IdentificationError(f"recordings have different sample times {sorted(Ts)} s")
    return segs
