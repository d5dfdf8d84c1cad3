"""The command timeline of the current timeline: stamps increasing, the values as received.

A small sorted buffer with the two questions the pairer asks: the latest command at or
before a stamp, and the newest stamp (which makes earlier measurements' commands final).
Bounded: beyond ``4·cap`` entries the oldest ``2·cap`` go.
"""
from __future__ import annotations

import bisect


class CommandBuffer:
    __slots__ = ("ts", "vs", "cap")

    def __init__(self, cap: int = 1000):
        self.ts: list = []
        self.vs: list = []
        self.cap = cap

    @property
    def head(self):
        """The newest stamp, or None."""
        return self.ts[-1] if self.ts else None

    def clear(self):
        self.ts.clear()
        self.vs.clear()

    def add(self, t_ns: int, u) -> str:
        """Store a command; ``"new"``, or ``"replaced"`` (a repeated stamp: the later wins, as
        a stable sort of a bag does)."""
        ts = self.ts
        if not ts or t_ns > ts[-1]:
            ts.append(t_ns)
            self.vs.append(u)
            how = "new"
        else:
            k = bisect.bisect_left(ts, t_ns)
            if k < len(ts) and ts[k] == t_ns:
                self.vs[k] = u
                return "replaced"
            ts.insert(k, t_ns)
            self.vs.insert(k, u)
            how = "new"
        if len(ts) > 4 * self.cap:
            del ts[: 2 * self.cap], self.vs[: 2 * self.cap]
        return how

    def at(self, t_ns: int):
        """(stamp, value) of the latest command at or before t_ns, or None."""
        ts = self.ts
        if ts and ts[-1] <= t_ns:
            return ts[-1], self.vs[-1]
        k = bisect.bisect_right(ts, t_ns) - 1
        return (ts[k], self.vs[k]) if k >= 0 else None
