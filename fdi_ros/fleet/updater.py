"""Status publication the diagnostic_updater way: a period, at once on a level change, the worst.

diagnostic_updater publishes each status once per period (1 s by default) and the
aggregator / rqt_robot_monitor show the latest one at 1 Hz, so a status that is ERROR for
0.1 s between two publications would never be seen. :class:`StatusThrottle` keeps, per
status key, the samples offered since the status was last published and publishes:

- at once when the level differs from the previous sample's (:meth:`offer` returns True),
- otherwise when the period is due (:meth:`due`, then :meth:`take` for every key),

each time with the *worst* level since the previous publication, the message of the first
sample at that level, the current sample's values, and the episode in values: ``level_now``
(the current sample's level), ``worst_onset`` (stamp of the first sample at the worst level,
s), ``worst_peak`` (the largest statistic among the samples at that level) and
``worst_samples`` (how many there were). A one-sample alarm is so published at once and
carried by the next periodic publication too, never lost to a 1 Hz reader. A key never
offered is not published. ROS-free; times are whatever clock the caller uses (the node
clock: sim time under ``use_sim_time``).
"""
from __future__ import annotations

import math


class _Window:
    __slots__ = ("worst", "worst_msg", "onset", "peak", "count", "now_level", "current")

    def __init__(self):
        self.worst = -1
        self.worst_msg = ""
        self.onset = math.nan
        self.peak = math.nan
        self.count = 0
        self.now_level = None
        self.current = None


class StatusThrottle:
    """Worst-level-since-last-publication bookkeeping for a set of status keys."""

    def __init__(self, period: float):
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(f"diagnostics_period: expected a number > 0 (seconds), got {period!r}")
        self.period = float(period)
        self.last_pub = None
        self._w: dict = {}

    def offer(self, key, level: int, stamp_s: float, status, statistic: float = math.nan) -> bool:
        """Record one sample of status ``key``: its ``level``, stamp, the status tuple
        ``(level, name, message, hardware_id, [(k, v str), …])`` and its decision statistic.
        True when the level changed from the previous sample (publish now)."""
        w = self._w.get(key)
        if w is None:
            w = self._w[key] = _Window()
        changed = w.now_level is not None and level != w.now_level
        if level > w.worst:
            w.worst, w.worst_msg, w.onset, w.peak, w.count = level, status[2], stamp_s, statistic, 1
        elif level == w.worst:
            w.count += 1
            if statistic > w.peak or (statistic == statistic and w.peak != w.peak):
                w.peak = statistic
        w.now_level = level
        w.current = status
        return changed

    def due(self, now: float) -> bool:
        """True when the period has passed since the last periodic publication (the first
        call starts the period)."""
        if self.last_pub is None:
            self.last_pub = now
            return False
        if now - self.last_pub >= self.period:
            self.last_pub = now
            return True
        return False

    def keys(self):
        return [k for k, w in self._w.items() if w.current is not None]

    def take(self, key):
        """The status tuple to publish for ``key`` (None if nothing was offered since it was
        last published and it has never been offered), and a new window. A key with no new
        sample is published again with its latest status (the aggregator expects updates)."""
        w = self._w.get(key)
        if w is None or w.current is None:
            return None
        lv, name, msg, hw, values = w.current
        if w.worst < 0:                      # nothing new: the latest status again
            worst, worst_msg, onset, peak, count = lv, msg, math.nan, math.nan, 0
        else:
            worst, worst_msg, onset, peak, count = w.worst, w.worst_msg, w.onset, w.peak, w.count
        text = worst_msg if worst == lv or worst_msg == msg else f"{worst_msg} (now: {msg})"
        # ``level`` (plotted by PlotJuggler) is the level published, ``level_now`` the sample's
        vals = [(k, str(worst)) if k == "level" else (k, v) for k, v in values]
        out = (worst, name, text, hw, vals + [
            ("level_now", str(lv)), ("worst_onset", repr(float(onset))),
            ("worst_peak", repr(float(peak))), ("worst_samples", str(count))])
        w.worst, w.worst_msg, w.onset, w.peak, w.count = -1, "", math.nan, math.nan, 0
        return out
