"""Measurements paired with the command of the same or latest earlier stamp (the offline rule).

The measurement and command streams are separate DDS topics, so the command stamped like a
measurement may arrive just after it. :class:`StampPairer` keeps the measurements waiting
until the command of their stamp is *final* (the rule of the estimator node):

- a command stamped at or after the measurement has arrived: the command is the one of the
  same or latest earlier stamp (``read_actuator_bag``'s pairing, so online equals offline);
- or the command stream has been silent for ``timeout`` seconds (a steady clock, checked
  when the caller asks with ``check_timeout``), or more than ``max_waiting`` measurements
  wait, or the caller forces it: the latest earlier command is *held* (flagged);
- or the command stream jumped back in time (a looped bag: a new timeline, see below).

Commands with a repeated or reordered stamp replace the tail of the timeline. A command
stamp more than ``jump_ns`` before the previous one opens a new timeline; measurements pair
within the oldest one until the caller moves on with :meth:`next_timeline` (when the
measurement stream jumps back too). With no command stream at all (``enabled`` false) every
measurement is ready at once. Values are opaque to the pairer (the command of every actuator
of one message). This module is the swappable pairing interface of the fleet core: the
project's ``fdi_ros.pairing`` package may replace it. ROS-free.
"""
from __future__ import annotations

import bisect
import time
from collections import deque


class StampPairer:
    """FIFO of measurements, released with their paired command."""

    def __init__(self, timeout: float, max_waiting: int, jump_ns: int, enabled: bool = True):
        self.timeout = float(timeout)
        self.max_waiting = int(max_waiting)
        self.jump_ns = int(jump_ns)
        self.enabled = bool(enabled)
        self.waiting = deque()            # (t_ns, item, arrival monotonic)
        self.segs = deque([([], [])])     # timelines: (stamps increasing, values)
        self.last_cmd_arrival = None
        self.held = 0                     # measurements released with a held command
        self.max_commands = 4 * max(1, self.max_waiting)

    def add_command(self, t_ns: int, value, now: float | None = None) -> None:
        ts, vs = self.segs[-1]
        if ts and ts[-1] - t_ns > self.jump_ns:
            self.segs.append(([], []))
            if len(self.segs) > 3:
                self.segs.popleft()
            ts, vs = self.segs[-1]
        k = bisect.bisect_left(ts, t_ns)     # a repeat or reordering replaces the tail
        del ts[k:], vs[k:]
        ts.append(t_ns)
        vs.append(value)
        if len(ts) > self.max_commands:
            cut = len(ts) - self.max_commands // 2
            del ts[:cut], vs[:cut]
        self.last_cmd_arrival = time.monotonic() if now is None else now

    def add_measurement(self, t_ns: int, item, now: float | None = None) -> None:
        self.waiting.append((t_ns, item, time.monotonic() if now is None else now))

    def next_timeline(self) -> None:
        """The measurements jumped back: pair the next ones within the next command
        timeline (or an empty one if the commands have not jumped yet)."""
        if len(self.segs) > 1:
            self.segs.popleft()
        else:
            self.segs[0] = ([], [])

    def _final(self, t_ns, arrived, now, check_timeout, force, n_waiting):
        if not self.enabled:
            return False
        ts = self.segs[0][0]
        if ts and ts[-1] >= t_ns:
            return False
        if len(self.segs) > 1 or force or n_waiting > self.max_waiting:
            return True
        if check_timeout:
            to = self.timeout
            if now - arrived >= to and (self.last_cmd_arrival is None
                                        or now - self.last_cmd_arrival >= to):
                return True
        return None

    def pop_ready(self, now: float | None = None, check_timeout: bool = False,
                  force: bool = False):
        """Release the measurements whose command is final, in order: a list of
        ``(t_ns, item, value or None, held)``; ``value`` None: no command at or before."""
        out = []
        w = self.waiting
        if not w:
            return out
        now = time.monotonic() if now is None else now
        ts, vs = self.segs[0]
        while w:
            t_ns, item, arrived = w[0]
            held = self._final(t_ns, arrived, now, check_timeout, force, len(w))
            if held is None:
                break
            w.popleft()
            if not self.enabled:
                out.append((t_ns, item, None, False))
                continue
            k = bisect.bisect_right(ts, t_ns) - 1
            if held:
                self.held += 1
            out.append((t_ns, item, vs[k] if k >= 0 else None, bool(held)))
        return out
