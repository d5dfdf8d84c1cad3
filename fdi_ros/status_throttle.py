"""Which level a diagnostic_updater-style status publishes, and when (ROS-free).

diagnostic_updater publishes each status once per period (1 s by default), and
diagnostic_aggregator / rqt_robot_monitor show the *latest* status at 1 Hz. A status that
was ERROR for one 10 ms sample between two publications, or that was published ERROR and
10 ms later OK, would never be seen there. :class:`StatusThrottle` is the one rule the
``detector`` and ``fleet`` nodes follow for their ``/diagnostics`` statuses:

- a status is published every ``period`` (:meth:`StatusThrottle.due`, then
  :meth:`StatusThrottle.roll`) and **at once on every level change** of its samples
  (:meth:`StatusThrottle.offer` returns True, also for a status's first sample);
- each publication carries the **worst level of the current window**, the window being the
  time since the previous *periodic* publication (a window starts with the level in force
  at its start). That window holds every sample since the status's previous publication of
  any kind, so the level is never below "the worst since the previous publication"; it is
  not reset by an at-once publication because a drop published at once as OK would end a
  one-sample alarm's visibility after one sample. So a level, once reached, stays the
  published level until the end of the next periodic window: at least one period, and a
  1 Hz reader of the latest status sees every alarm;
- a **drop** (e.g. ERROR → OK) is still published at once: the level stays the window's
  worst, ``level_now`` is the new level and the message says "ERROR since the last report,
  from t=… to … s: …; now OK: …". The published level follows at the next periodic
  publication after the window that held the ERROR.
- **STALE** (no input for the node's ``stale_timeout``) is published at once when it begins
  and is the worst level while it lasts, but it is not latched: the first sample after it
  starts a new window, so the status shows the data's own level at once (an ERROR at
  start-up is not hidden behind the STALE that preceded the first sample). STALE says
  the input stopped; it is not a decision to be caught by a 1 Hz reader.

:meth:`StatusThrottle.report` gives the level, message and the episode's values:
``level_now``, ``worst_onset`` (stamp at which the worst level began, also when that was
before the window), ``worst_end`` (last stamp at that level), ``peak_statistic`` /
``peak_time`` / ``peak_estimate`` (largest decision statistic at the worst level, its stamp
and estimate) and ``samples`` (in the window). Stamps are whatever the caller offers (the
decisions' stamps; the node clock for STALE).
"""
from __future__ import annotations

import math

LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
STALE = 3
_NAN = math.nan
_NINF = -math.inf


class _Status:
    __slots__ = ("now", "since", "t", "msg", "stat", "est", "payload",
                 "worst", "onset", "end", "worst_msg", "peak", "peak_t", "peak_est", "n")

    def __init__(self, level, t):
        self.now, self.since = level, t
        self.worst = -1
        self.n = 0
        self.payload = None


class StatusThrottle:
    """Per status key: the window's worst level and its episode; when to publish."""

    def __init__(self, period: float):
        if isinstance(period, bool) or not isinstance(period, (int, float)) or \
                not (period > 0 and math.isfinite(period)):
            raise ValueError(f"diagnostics_period: expected a number > 0 (seconds), got {period!r}")
        self.period = float(period)
        self.last_pub = None
        self._s: dict = {}

    def __contains__(self, key) -> bool:
        return key in self._s

    def keys(self) -> list:
        """Every status key offered so far, in first-offer order."""
        return list(self._s)

    def offer(self, key, level: int, t: float, statistic: float = _NAN, estimate: float = _NAN,
              message: str = "", payload=None) -> bool:
        """One sample of status ``key`` at stamp ``t`` [s]: its ``level``, decision
        ``statistic`` and ``estimate`` (NaN when it has none), ``message``; ``payload`` is kept
        for the caller (:meth:`payload`). True when the level differs from the key's previous
        sample or this is its first: publish the status now."""
        s = self._s.get(key)
        if s is None:
            s = self._s[key] = _Status(level, t)
            changed = True
        elif level != s.now:
            if s.now == STALE:          # input again: the STALE is not carried into its window
                s.worst, s.n = -1, 0
            s.now, s.since = level, t
            changed = True
        else:
            changed = False
        s.n += 1
        s.t, s.msg, s.stat, s.est, s.payload = t, message, statistic, estimate, payload
        if level > s.worst:             # a new worst: its episode began when this level did
            s.worst, s.onset, s.peak, s.peak_t, s.peak_est = level, s.since, _NINF, _NAN, _NAN
            s.worst_msg = message
        if level == s.worst:
            s.end = t
            if statistic > s.peak or (s.peak == _NINF and statistic == statistic):
                s.peak, s.peak_t, s.peak_est, s.worst_msg = statistic, t, estimate, message
        return changed

    def payload(self, key):
        """The ``payload`` of the key's latest sample."""
        return self._s[key].payload

    def level(self, key) -> int:
        """The level the key publishes now (the window's worst)."""
        return self._s[key].worst

    def report(self, key) -> tuple:
        """(level, message, [(value key, value)]) of ``key`` now: the window's worst level,
        the message (the latest sample's, or "<worst> since the last report, from t=… to … s:
        <its message>; now <level>: <latest>" when the level has dropped) and the episode's
        values (numbers as floats, counts and levels as strings)."""
        s = self._s[key]
        worst, now, msg = s.worst, s.now, s.msg
        if worst > now:
            msg = (f"{LEVEL_NAMES.get(worst, worst)} since the last report, from t={s.onset:.3f} "
                   f"to {s.end:.3f} s: {s.worst_msg}; now {LEVEL_NAMES.get(now, now)}: {msg}")
        peak = s.peak if s.peak != _NINF else _NAN
        return worst, msg, [("level_now", str(now)), ("worst_onset", s.onset), ("worst_end", s.end),
                            ("peak_statistic", peak), ("peak_time", s.peak_t if peak == peak else _NAN),
                            ("peak_estimate", s.peak_est if peak == peak else _NAN),
                            ("samples", str(s.n))]

    def due(self, now: float) -> bool:
        """True when ``period`` has passed since the previous periodic publication (the first
        call starts the period): publish every key, then :meth:`roll`."""
        if self.last_pub is None:
            self.last_pub = now
            return False
        if now - self.last_pub >= self.period:
            self.last_pub = now
            return True
        return False

    def roll(self) -> None:
        """A periodic publication was made: every window starts over with the level in force
        (its episode's onset kept, the peak from the latest sample)."""
        for s in self._s.values():
            s.worst, s.onset, s.end, s.n, s.worst_msg = s.now, s.since, s.t, 0, s.msg
            if s.stat == s.stat:
                s.peak, s.peak_t, s.peak_est = s.stat, s.t, s.est
            else:
                s.peak, s.peak_t, s.peak_est = _NINF, _NAN, _NAN
