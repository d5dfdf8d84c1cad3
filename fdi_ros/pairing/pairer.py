"""StreamPairer: measurements and commands with stamps in, filter steps and counted drops out.

One state machine for the node and the offline reader (docs/PAIRING.md). Three layers:

1. **Timeline check, per stream.** A stamp is on the current timeline when it continues that
   stream (measurements: after the latest one by less than 1.5·T; commands: not further back
   than ``jump_threshold`` and not further ahead than ``command_lead`` of both streams).
   Otherwise it is a *candidate*: a measurement step forward of at least 1.5·T (a gap) is held
   until the next measurement shows whether it continues there; a stamp further back than
   ``jump_threshold``, further ahead than ``max_gap``, or (before any measurement) far from
   the commands is held as the start of a possible new timeline. Messages of one stream
   arrive in order, so when a stream returns to the current timeline its candidates were
   strays: they are dropped and counted (``stale_stamps``/``future_stamps``,
   ``commands_stale``/``commands_future``).
2. **Timeline change, both streams.** A candidate timeline is confirmed when measurements and
   commands both jumped to it (their first stamps within ``jump_threshold``, ``confirm`` + 1
   messages in all), or when ``confirm`` measurements continue it. Then the old timeline's waiting measurements are
   finished (their commands held), every buffer is cleared, the filter is reset (RESET) and
   the new timeline starts with the candidates. A stray on either stream alone never moves
   the timeline.
3. **Pairing on the timeline.** Measurement k is stepped (STEP) as soon as the command of
   t_{k-1} is final, with the latest command known at or before t_k as a provisional one; its
   own command is final (FINAL) when a command stamped at or after t_k is on the timeline,
   when the command stream was silent for ``pairing_timeout`` (held, ``commands_held``),
   or when more than ``max_pending`` measurements wait. Until a usable command was seen on a
   timeline, a measurement waits for its own command (``no_command`` if there is none at or
   before it). A malformed command holds the last valid one.

Every received measurement ends in exactly one of: paired (stepped), dropped with a reason,
or waiting (``unaccounted()`` is 0); gaps are counted as ``missing_samples``. ``reset()``
(the node's ``~/reset``) clears all state. ROS-free; time in ns of stamps, ``now`` in seconds
of the caller's clock (only ``tick`` and held commands use it).
"""
from __future__ import annotations

from collections import deque

from .commands import CommandBuffer
from .config import PairingConfig
from .events import DROP, DROP_REASONS, FINAL, NOTE, RESET, STEP, new_counters


def _s(t_ns) -> str:
    return f"{t_ns / 1e9:.6f} s"


class StreamPairer:
    def __init__(self, cfg: PairingConfig, valid=None):
        self.cfg = cfg
        self.valid = valid if valid is not None else (lambda u: True)
        self._thr = int(round(cfg.jump_threshold * 1e9))
        self._lead = int(round(cfg.command_lead * 1e9))
        self._gap = cfg.gap_ns
        self._max_gap = int(round(cfg.max_gap * 1e9))
        self._T = cfg.sample_time * 1e9
        self.counts = new_counters()
        self.last_problem = ""
        self.out: list = []
        self._clear("start")

    # ------------------------------------------------------------------ state
    def reset(self, why: str = "service"):
        """Forget everything about the streams (timelines, buffers, candidates); the next
        message starts a new timeline. Counters are kept; measurements still waiting are
        counted as ``reset_discarded``."""
        self.counts["reset_discarded"] += self.waiting
        self._clear(why)

    def _clear(self, why):
        self.cmds = CommandBuffer(self.cfg.max_pending)
        self.pending: deque = deque()   # (t_ns, item, arrived)
        self.open = None                # (t_ns, arrived, provisional u) stepped, not final
        self.h_m = None                 # latest measurement stamp on the timeline
        self.epoch_ns = None
        self.u_last = None              # last valid final command of this timeline
        self.last_final = None          # latest measurement stamp whose command is final
        self.last_cmd_arrival = None
        self.m_cand: list = []          # [(t_ns, item, arrived, valid)]
        self.m_kind = None              # gap | ahead | back | off
        self.c_ahead: list = []         # [(t_ns, u)] commands waiting for the measurements
        self.c_cand: list = []          # [(t_ns, u)] commands of a possible other timeline
        self.c_kind = None              # ahead | back
        self._gaps: deque = deque(maxlen=64)   # [lo, hi, missing left] of recent gaps
        self._why = why

    @property
    def waiting(self) -> int:
        """Measurements received and neither stepped nor dropped yet."""
        return len(self.pending) + len(self.m_cand)

    def unaccounted(self) -> int:
        """measurements − paired − dropped − waiting: 0 unless there is a bug."""
        c = self.counts
        return c["measurements"] - c["paired"] - sum(c[k] for k in DROP_REASONS) - self.waiting

    # ------------------------------------------------------------------ input
    def measurement(self, t_ns: int, item, valid: bool = True, now: float = 0.0) -> list:
        """A measurement stamped ``t_ns`` (``valid``: its values are usable; a malformed one
        on the timeline is still stepped, the filter rejects it, as offline). → events."""
        self.out = []
        self.counts["measurements"] += 1
        e = (t_ns, item, now, valid)
        run = self.m_cand
        if run:
            last = run[-1][0]
            if self.m_kind == "gap":
                if t_ns == last:
                    self._drop(e, "duplicates", f"repeated stamp {_s(t_ns)}")
                    return self.out
                if t_ns > last or self._classify_m(t_ns) in ("back", "ahead", "off"):
                    self._accept_held()            # continued after it (or a stray did): a gap
            elif 0 < t_ns - last <= self._thr and valid:
                run.append(e)
                self._maybe_change(now)
                return self.out
        kind = self._classify_m(t_ns)
        if self.m_cand and kind not in ("back", "ahead", "off"):
            self._drop_m_cand()                    # the stream is back: the candidates strayed
        if kind in ("start", "next"):
            self._accept(e)
        elif not valid and kind != "gap":        # nothing usable, off the timeline: rejected
            self._drop(e, "malformed", f"malformed measurement stamped {_s(t_ns)}, off the "
                                       f"timeline (latest {_s(self.h_m or 0)})")
        elif kind == "dup":
            self._drop(e, "duplicates", f"repeated stamp {_s(t_ns)}")
        elif kind == "ooo":
            self._fill_gap(t_ns)
            self._drop(e, "out_of_order", f"out-of-order stamp {_s(t_ns)} after {_s(self.h_m)}")
        elif kind == "gap":
            self.m_cand, self.m_kind = [e], "gap"
            self._agree()
        else:
            if self.m_cand:
                self._drop_m_cand()
            self.m_cand, self.m_kind = [e], kind
            self._agree()
        return self.out

    def command(self, t_ns: int, u, now: float = 0.0) -> list:
        """A command stamped ``t_ns`` with the value ``u`` (the caller's representation,
        ``valid(u)`` says whether it is usable). → events."""
        self.out = []
        c = self.counts
        c["commands"] += 1
        self.last_cmd_arrival = now
        run, ahead = self.c_cand, self.c_ahead
        if run and 0 < t_ns - run[-1][0] <= self._thr:
            run.append((t_ns, u))
            self._agree()
            return self.out
        if ahead and 0 < t_ns - ahead[-1][0] <= self._thr:
            ahead.append((t_ns, u))                # still leading the measurements
            return self.out
        kind = self._classify_c(t_ns)
        if kind == "near":
            ahead.append((t_ns, u))
            return self.out
        if kind != "on":                           # another timeline, or a stray
            if run:
                self._drop_c_cand()
            self.c_cand, self.c_kind = [(t_ns, u)], kind
            self._agree()
            return self.out
        if run:
            self._drop_c_cand()                    # the stream is back: the candidates strayed
        if ahead:
            self._count_c_cand(ahead, "ahead")
            ahead.clear()
        if self.last_final is not None and t_ns <= self.last_final:
            c["commands_late"] += 1    # kept for later measurements; the final ones stay
            self._note("cmdlate", f"command stamped {_s(t_ns)} arrived after the measurement "
                                  f"at {_s(self.last_final)} was final")
        if self.cmds.add(t_ns, u) == "replaced":
            c["commands_replaced"] += 1
        self._drain(now)
        if self.m_cand:
            self._maybe_change(now)
        return self.out

    def tick(self, now: float) -> list:
        """The clock: hold commands of a silent command stream, accept a gap's last sample."""
        self.out = []
        run = self.m_cand
        if run and now - run[0][2] >= self.cfg.pairing_timeout:
            if self.m_kind == "gap":
                self._accept_held()
            else:
                self._maybe_change(now, force=True)
        if self.pending or self.open is not None:
            self._drain(now, check_timeout=True)
        return self.out

    def flush(self) -> list:
        """The end of the streams: decide every candidate and waiting measurement."""
        self.out = []
        if self.m_cand:
            if self.m_kind == "gap":
                self._accept_held()
            else:
                self._maybe_change(0.0, force=True)
                if self.m_cand:
                    self._drop_m_cand()
        self._drain(0.0, force=True)
        return self.out

    # ------------------------------------------------------------------ timelines
    def _classify_m(self, t):
        h = self.h_m
        if h is None:
            hc = self.cmds.head
            return "start" if hc is None or abs(t - hc) <= self._thr else "off"
        if t == h:
            return "dup"
        if t < h:
            return "ooo" if h - t <= self._thr else "back"
        if t - h < self._gap:
            return "next"
        return "ahead" if 0 < self._max_gap < t - h else "gap"

    def _classify_c(self, t):
        hc, hm = self.cmds.head, self.h_m
        back = hc if hc is not None else hm
        if back is None:
            return "on"
        if t < back - self._thr:
            return "back"
        fwd = max(x for x in (hc, hm) if x is not None)
        if t <= fwd + self._lead:
            return "on"
        return "near" if t <= fwd + self._thr and not self.c_ahead else "ahead"

    def _agree(self):
        """Both streams jumped to the same place: the timeline changes (or, for a held gap,
        the gap is real)."""
        m, cc = self.m_cand, self.c_cand
        if not (m and cc) or abs(cc[0][0] - m[0][0]) > self._thr or \
                len(m) + len(cc) <= self.cfg.confirm:     # one stray on each stream is not enough
            return
        if self.m_kind != "gap":
            self._change()

    def _maybe_change(self, now, force=False):
        """Measurements alone confirm a new timeline once ``confirm`` of them continue it;
        the change waits while the old timeline's measurements still expect their commands
        (a loop seam where the next loop's measurements come before the last commands), until
        those arrive, the commands move too (``_agree``), ``pairing_timeout`` or the end."""
        run = self.m_cand
        if self.m_kind == "gap" or len(run) < self.cfg.confirm:
            return
        if force or (self.open is None and not self.pending) or len(run) > self.cfg.max_pending:
            self._change()

    def _change(self):
        run, kind = self.m_cand, self.m_kind
        self.m_cand, self.m_kind = [], None
        now = run[-1][2]
        self._drain(now, force=True)               # the old timeline's waiting measurements
        cands, ckind = self.c_cand, self.c_kind
        self.c_cand, self.c_kind = [], None
        if cands and abs(cands[0][0] - run[0][0]) > self._thr:
            self._count_c_cand(cands, ckind)
            cands = []
        old, c = self.h_m, self.counts
        c["time_jump_resets"] += 1
        if kind == "ahead" and old is not None:    # the stamps skipped are missing too
            n = int(round((run[0][0] - old) / self._T)) - 1
            c["missing_samples"] += n
            c["missing_in_jumps"] += n
        self._clear({"back": "jump back", "ahead": "jump ahead"}.get(kind, "other timeline"))
        way = {"back": "back", "ahead": "ahead"}.get(kind, "to another timeline")
        text = (f"time jumped {way}" + (f" from {_s(old)}" if old is not None else "")
                + f" to {_s(run[0][0])} on the measurements" + (" and the commands" if cands else "")
                + " (looped bag, new recording or clock jump): filter reset")
        self._note("jump", text)
        first = run[0][0]
        for t_ns, u in cands:
            if t_ns <= first:
                self.cmds.add(t_ns, u)
            else:                                  # after the first measurement: wait for it
                self.c_ahead.append((t_ns, u))
        for e in run:
            self._accept(e)

    def _accept_held(self):
        run = self.m_cand
        self.m_cand, self.m_kind = [], None
        for e in run:
            self._accept(e)

    def _promote(self):
        """Commands waiting ahead that the measurements have reached join the timeline."""
        cc, h = self.c_ahead, self.h_m
        if not cc or h is None:
            return
        k = 0
        while k < len(cc) and cc[k][0] <= h:
            self.cmds.add(*cc[k])
            k += 1
        del cc[:k]

    def _drop_m_cand(self):
        kind = self.m_kind
        reason = "stale_stamps" if kind in ("back", "off") else "future_stamps"
        for e in self.m_cand:
            self._drop(e, reason, f"dropped a measurement stamped {_s(e[0])}: "
                                  + ("another timeline" if kind in ("back", "off") else
                                     f"{(e[0] - (self.h_m or 0)) / 1e9:.6g} s ahead")
                                  + f" of the latest {_s(self.h_m or 0)}, and the stream did "
                                    f"not continue there (max_gap {self.cfg.max_gap:g} s)")
        self.m_cand, self.m_kind = [], None

    def _drop_c_cand(self):
        self._count_c_cand(self.c_cand, self.c_kind)
        self.c_cand, self.c_kind = [], None

    def _count_c_cand(self, cands, kind):
        key = "commands_stale" if kind == "back" else "commands_future"
        self.counts[key] += len(cands)
        self._note(key, f"dropped {len(cands)} command(s) stamped {_s(cands[0][0])}"
                        f"{'' if len(cands) == 1 else ' …'}: "
                        f"{'stale' if kind == 'back' else 'ahead'} of the timeline "
                        f"(latest measurement {_s(self.h_m or 0)}, command "
                        f"{_s(self.cmds.head or 0)})")

    # ------------------------------------------------------------------ measurements
    def _accept(self, e):
        t_ns, item, now, _ = e
        h = self.h_m
        if h is not None and t_ns - h >= self._gap:
            n = int(round((t_ns - h) / self._T)) - 1
            c = self.counts
            c["gaps"] += 1
            c["missing_samples"] += n
            self._gaps.append([h, t_ns, n])
            self._note("gap", f"gap in measurement stamps: {_s(h)} -> {_s(t_ns)}; the filter "
                              f"predicts across it")
        self.h_m = t_ns
        if self.epoch_ns is None:
            self.epoch_ns = t_ns
            self.out.append((RESET, t_ns, self._why))
        self.pending.append((t_ns, item, now))
        self._promote()
        self._drain(now)

    def _fill_gap(self, t_ns):
        """A late measurement inside a counted gap is not missing after all."""
        for g in self._gaps:
            if g[0] < t_ns < g[1] and g[2] > 0:
                g[2] -= 1
                self.counts["missing_samples"] -= 1
                return

    def _drop(self, e, reason, text):
        self.counts[reason] += 1
        self.last_problem = text
        self.out.append((DROP, e[0], e[1], reason, text))

    def _note(self, key, text):
        self.last_problem = text
        self.out.append((NOTE, key, text))

    # ------------------------------------------------------------------ pairing
    def _drain(self, now, check_timeout=False, force=False):
        pending, out = self.pending, self.out
        while True:
            op = self.open
            if op is not None:
                held = self._final(op[0], op[1], now, check_timeout, force, len(pending) + 1)
                if held is None:
                    return
                self.open = None
                u = self._resolve(op[0], held)
                out.append((FINAL, op[0], u, u is not None and u != op[2]))
            if not pending:
                return
            t_ns, item, arrived = pending[0]
            if self.u_last is not None:
                u = self._provisional(t_ns)
                if u is not None:
                    pending.popleft()
                    self.open = (t_ns, arrived, u)
                    self.counts["paired"] += 1
                    out.append((STEP, t_ns, item, u))
                    continue
            held = self._final(t_ns, arrived, now, check_timeout, force, len(pending))
            if held is None:
                return
            pending.popleft()
            u = self._resolve(t_ns, held)
            if u is None:
                self._drop((t_ns, item), "no_command", self.last_problem)
            else:
                self.counts["paired"] += 1
                out.append((STEP, t_ns, item, u))
                out.append((FINAL, t_ns, u, False))

    def _final(self, t_ns, arrived, now, check_timeout, force, waiting):
        """The command for t_ns is final: False (a command at or after it is on the
        timeline), True (held), None (not yet)."""
        h = self.cmds.head
        if h is not None and h >= t_ns:
            return False
        to = self.cfg.pairing_timeout
        if check_timeout and now - arrived >= to and (
                self.last_cmd_arrival is None or now - self.last_cmd_arrival >= to):
            return True
        if force or waiting > self.cfg.max_pending:
            return True
        return None

    def _provisional(self, t_ns):
        got = self.cmds.at(t_ns)
        if got is None:
            return None
        return got[1] if self.valid(got[1]) else self.u_last

    def _resolve(self, t_ns, held):
        """The final command for t_ns (latest at or before it; the last valid one if that is
        malformed), counted; None: there is none."""
        c = self.counts
        self.last_final = t_ns if self.last_final is None else max(self.last_final, t_ns)
        got = self.cmds.at(t_ns)
        if got is None:
            self._note("nocmd", f"no command at or before {_s(t_ns)}: measurement not used")
            return None
        ts, u = got
        if held:
            c["commands_held"] += 1
            self._note("held", f"no command arrived for the measurement at {_s(t_ns)}: "
                               f"holding the one of {_s(ts)}")
        if not self.valid(u):
            if self.u_last is None:
                self._note("nocmd", f"no valid command at or before {_s(t_ns)}: not used")
                return None
            c["commands_held"] += 1
            self._note("held", f"invalid command at {_s(ts)}: holding the last valid one")
            u = self.u_last
        self.u_last = u
        return u
