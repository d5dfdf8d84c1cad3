"""Joint names → indices of a ``sensor_msgs/JointState``, re-resolved when the order changes.

A robot's ``/joint_states`` carries every joint in one message, in any order, and a driver
may change the order between messages. A :class:`JointMap` is built once for the joints a
monitor needs (``[(field, joint), …]``, e.g. the velocity of ``motor`` and the position of
``servo`` for each actuator) and resolves them against a message's ``name`` list; the
resolution is cached per distinct name order (a few orders at most in practice), so the
per-message cost is a dictionary look-up and one gather (of the wanted fields' arrays laid
end to end, when every joint is there and the arrays are whole). :meth:`JointMap.extract`
returns the wanted values and, for each, ``None`` or the reason it is not usable, in words:

- a joint missing from ``name`` (``"no joint 'wrist_3' in joint_states name [...]"``),
- a ``velocity``/``position`` array whose length does not match ``name`` (the JointState
  rule: each array is empty or has one value per name; the single-actuator nodes reject such
  a message the same way, ``bagio.actuator_bag._measurement``),
- a non-finite value (``"velocity[motor] is nan"``).

Values that are not usable are NaN. ROS-free (duck-typed on ``name``/``position``/``velocity``).
"""
from __future__ import annotations

import math

import numpy as np

FIELDS = ("position", "velocity", "effort")


class JointMapError(ValueError):
    """The joints asked for are malformed (empty name, unknown field)."""


class JointMap:
    """The values ``msg.<field>[index of joint]`` for a fixed list of (field, joint)."""

    def __init__(self, wanted):
        wanted = [(str(f), j) for f, j in wanted]
        for f, j in wanted:
            if f not in FIELDS:
                raise JointMapError(f"field {f!r}: expected one of {', '.join(FIELDS)}")
            if not isinstance(j, str) or not j:
                raise JointMapError(f"joint name {j!r}: expected a non-empty string")
        self.wanted = wanted
        self.fields = tuple(sorted({f for f, _ in wanted}, key=FIELDS.index))
        # per field: the positions in ``wanted`` that read it
        self._slots = {f: np.array([i for i, (g, _) in enumerate(wanted) if g == f], np.int64)
                       for f in self.fields}
        self._cache: dict = {}
        self.resolutions = 0          # distinct name orders resolved (a statistic)

    def __len__(self) -> int:
        return len(self.wanted)

    def _resolve(self, names: tuple):
        """(per field: index array into the message's array, or None when a joint is
        missing; per wanted entry: None or the reason its joint is missing)."""
        pos = {}
        for i, n in enumerate(names):
            pos.setdefault(n, i)          # a repeated name: its first occurrence
        why = [None] * len(self.wanted)
        idx = {}
        for f in self.fields:
            slots = self._slots[f]
            ix = np.empty(len(slots), np.int64)
            for k, s in enumerate(slots):
                j = self.wanted[s][1]
                i = pos.get(j, -1)
                if i < 0:
                    shown = list(names) if len(names) <= 12 else list(names[:12]) + ["…"]
                    why[s] = f"no joint {j!r} in joint_states name {shown}"
                    i = 0
                ix[k] = i
            idx[f] = ix
        self.resolutions += 1
        # every joint there: where each wanted value is in the fields' arrays laid end to end
        # (in self.fields order), for the one-gather path of extract
        comb = None
        if all(w is None for w in why):
            n = len(names)
            comb = np.empty(len(self.wanted), np.int64)
            for fi, f in enumerate(self.fields):
                comb[self._slots[f]] = fi * n + idx[f]
        return idx, why, comb

    def extract(self, msg):
        """``(values, problems)``: a float array with one value per wanted (field, joint)
        (NaN where not usable) and a list with ``None`` or the reason for each."""
        names = tuple(msg.name)
        got = self._cache.get(names)
        if got is None:
            got = self._resolve(names)
            if len(self._cache) >= 64:
                self._cache.clear()
            self._cache[names] = got
        idx, why, comb = got
        n = len(names)
        if comb is not None:
            # the usual message: every joint there, arrays of the right length, all finite
            cat = []
            for f in self.fields:
                arr = getattr(msg, f)
                if len(arr) != n:
                    break
                cat.extend(arr)
            else:
                out = np.array(cat, float)[comb]
                if np.isfinite(out).all():
                    return out, list(why)
        out = np.full(len(self.wanted), math.nan)
        problems = list(why)
        for f in self.fields:
            arr = getattr(msg, f)
            slots = self._slots[f]
            if len(arr) != n:
                for s in slots:
                    if problems[s] is None:
                        problems[s] = f"{f} has {len(arr)} values for {n} names"
                continue
            a = np.asarray(arr, float)
            v = a[idx[f]] if n else np.full(len(slots), math.nan)
            out[slots] = v
        bad = ~np.isfinite(out)
        if bad.any():
            for s in np.flatnonzero(bad):
                if problems[s] is None:
                    f, j = self.wanted[s]
                    problems[s] = f"{f}[{j}] is {out[s]}"
        for s, p in enumerate(problems):
            if p is not None:
                out[s] = math.nan
        return out, problems
