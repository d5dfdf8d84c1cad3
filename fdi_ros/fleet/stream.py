"""The fleet's message glue: JointState / Float64MultiArray messages in, per-sample outcomes out.

:class:`FleetStream` is what the node does with each message, without ROS: a measurement
JointState is read once for every actuator (:meth:`Fleet.measurements`), a JointState
command once for every JointState-sourced actuator, a Float64MultiArray is stored as the
array command in force (kept with each measurement as it arrives). Measurements and
JointState commands are paired by the project's :class:`~fdi_ros.pairing.StreamPairer`,
the same state machine as the single-actuator estimator and the offline reader
(``read_actuator_bag``): the command of the same or latest earlier stamp, duplicates and
out-of-order stamps dropped, a new timeline (looped bag) restarting every filter, held
commands when the command stream falls silent for ``pairing_timeout``. Its events are
applied to the :class:`~.monitor.Fleet`: STEP steps every actuator (provisional command),
FINAL puts the final one in place, RESET restarts all filters with the timeline's epoch, a
``no_command`` drop is a rejected sample for every actuator (as offline) and other drops and
notes are kept in :attr:`FleetStream.notes` for the caller to log. When no actuator takes
its command from a JointState, each measurement is its own command stamp (the pairer still
handles the timeline). Every method returns the samples decided: ``[(t_ns, [Outcome]*N)]``.
ROS-free.
"""
from __future__ import annotations

import math

import numpy as np

from ..pairing import DROP, FINAL, NOTE, RESET, STEP, PairingConfig, StreamPairer

_ARRAY_ONLY = ("array-only",)


def _usable(u) -> bool:
    """A JointState command message is usable when any actuator's command in it is finite."""
    return u is _ARRAY_ONLY or any(math.isfinite(x) for x in u[0])


class FleetStream:
    def __init__(self, fleet, pairing_timeout: float = 0.1, jump_threshold: float = 0.5,
                 max_pending: int = 1000):
        self.fleet = fleet
        cfgs = [s.config for s in fleet.specs]
        gaps = [c.max_gap for c in cfgs if c.max_gap > 0]
        self.pcfg = PairingConfig(sample_time=min(c.sample_time for c in cfgs),
                                  max_gap=min(gaps) if gaps else 0.0,
                                  jump_threshold=jump_threshold, pairing_timeout=pairing_timeout,
                                  max_pending=max_pending)
        self.pairer = StreamPairer(self.pcfg, valid=_usable)
        self.uses_js = fleet.commands.uses_joint_state
        self.notes: list = []           # (key, text) to log: drops and the pairer's notes
        self.drops = 0
        self._nan = np.full(fleet.n, math.nan)

    # ------------------------------------------------------------------ input
    def measurement(self, msg, now: float, t_ns: int | None = None):
        if t_ns is None:
            st = msg.header.stamp
            t_ns = int(st.sec) * 1_000_000_000 + int(st.nanosec)
        f = self.fleet
        Y, why = f.measurements(msg)
        item = (Y, why, f.commands.snapshot())
        out = []
        if not self.uses_js:
            out += self._apply(self.pairer.command(t_ns, _ARRAY_ONLY, now))
        valid = any(w is None for w in why)
        return out + self._apply(self.pairer.measurement(t_ns, item, valid, now))

    def command(self, msg, now: float, t_ns: int | None = None):
        if t_ns is None:
            st = msg.header.stamp
            t_ns = int(st.sec) * 1_000_000_000 + int(st.nanosec)
        v, why = self.fleet.commands.from_joint_state(msg)
        return self._apply(self.pairer.command(t_ns, (tuple(v.tolist()), tuple(why)), now))

    def array(self, data) -> None:
        self.fleet.commands.on_array(data)

    def tick(self, now: float):
        return self._apply(self.pairer.tick(now))

    def flush(self):
        return self._apply(self.pairer.flush())

    def reset(self, why: str = "service") -> None:
        self.pairer.reset(why)
        self.fleet.reset()

    # ------------------------------------------------------------------ events
    def _commands(self, item, u):
        if u is None or u is _ARRAY_ONLY:
            return self.fleet.commands.assemble(None, None, item[2])
        return self.fleet.commands.assemble(u[0], u[1], item[2])

    def _apply(self, events):
        out = []
        f = self.fleet
        for ev in events:
            kind = ev[0]
            if kind == STEP:
                t_ns, item, u = ev[1], ev[2], ev[3]
                self._item = item
                U, uwhy = self._commands(item, u)
                out.append((t_ns, f.step(t_ns, item[0], item[1], U, uwhy)))
            elif kind == FINAL:
                if ev[3]:                   # differs from the provisional one
                    U, _ = self._commands(self._item, ev[2])
                    f.finalize(U)
            elif kind == RESET:
                f.reset(ev[1])
            elif kind == DROP:
                if ev[3] == "no_command":   # kept, as offline: every actuator rejects it
                    t_ns, item = ev[1], ev[2]
                    if item is not None and len(item) == 3:
                        U, uwhy = self.fleet.commands.assemble(None, None, item[2])
                        out.append((t_ns, f.step(t_ns, item[0], item[1], U, uwhy)))
                        f.finalize(U)
                        continue
                self.drops += 1
                self.notes.append((ev[3], ev[4]))
            elif kind == NOTE:
                self.notes.append((ev[1], ev[2]))
        if len(self.notes) > 200:
            del self.notes[:100]
        return out
