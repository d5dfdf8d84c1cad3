"""The fleet's ``DiagnosticStatus`` messages: every sample's CDR bytes, and /diagnostics.

Status names follow diagnostic_updater: ``"<node>: <actuator> <fault label>"`` per actuator
and fault, ``"<node>: <actuator> filter"`` per actuator, ``hardware_id`` per actuator. A
fault status carries exactly the detector node's values (``nodes.detector_status``:
``estimate``, ``sigma``, ``threshold`` (the alarm level on the estimate's scale),
``statistic``, ``statistic_threshold``, ``level``, ``onset``, ``param``, ``rule`` and the
rule's own values, floats as ``repr``), so each actuator's statuses equal a single-actuator
detector's bit for bit.

:class:`FleetStatuses` does the per-sample work of the node in one pass over the N outcomes
of a sample: it offers every status to the :class:`~fdi_ros.status_throttle.StatusThrottle`
(the worst level of the window, at once on a level change) and writes the sample's
``fdi/status`` ``DiagnosticArray`` as CDR bytes directly. The constant parts of each status
(its name, hardware_id, the value keys, ``param`` and ``rule``) are encoded once at start;
per sample only the level, the message and the float values are written, a float that
repeats (``statistic_threshold``, ``onset``, NaN) from a small memo. The bytes are exactly
``nodes.cdr.encode_array`` of the statuses (checked in ``test/test_fleet_core.py``). The
``/diagnostics`` statuses (:meth:`FleetStatuses.diagnostics`, a few per second) are built
from the throttle's report with the generic encoder. ROS-free.
"""
from __future__ import annotations

import math

from ..nodes.cdr import LEVEL_OCTETS, array_head, cdr_string, cdr_string_last

STALE = 3
_NAN = math.nan
_TAIL = (b"\x00\x00\x00\x00", b"\x00\x00\x00", b"\x00\x00", b"\x00")
#: the CDR length field of a string of n characters (n + 1 with the NUL), by n
_LEN = tuple((n + 1).to_bytes(4, "little") for n in range(64))
_V_NAN = cdr_string("nan")
#: the value keys of a fault status, in order (the rule's own values follow)
FAULT_KEYS = ("estimate", "sigma", "threshold", "statistic", "statistic_threshold", "level",
              "onset", "param", "rule")


def _fv(x) -> bytes:
    """The padded CDR string of ``repr(float(x))``."""
    s = repr(float(x))
    return _LEN[len(s)] + s.encode() + _TAIL[len(s) & 3] if len(s) < 64 else cdr_string(s)


def fault_bound(rule, s) -> float:
    """The alarm level on the estimate's own scale, as the detector node reports it
    (``nodes.detector_status.status_fields``): ``s.bound`` for ``load_baseline`` / ``level``
    rules, C·σ for ``threshold`` / ``rebase`` / ``vector``, else the statistic's threshold."""
    kind = getattr(rule, "rule", "")
    if kind in ("load_baseline", "level") and math.isfinite(s.bound):
        return s.bound
    return s.threshold * s.sigma if kind in ("threshold", "rebase", "vector") else s.threshold


class _Row:
    """The constant parts of one actuator's status of one fault."""

    __slots__ = ("key", "name", "rule", "kind", "name_b", "head_b", "tail_b", "r")

    def __init__(self, key, name, hw, rule):
        self.key, self.name, self.rule = key, name, rule
        self.kind = getattr(rule, "rule", "")
        self.name_b = cdr_string(name)
        self.head_b = cdr_string(hw) + len(FAULT_KEYS).to_bytes(4, "little") + cdr_string("estimate")
        last = cdr_string_last(self.kind)
        self.tail_b = cdr_string("param") + cdr_string(rule.param) + cdr_string("rule") + last
        self.r = (len(last) - 4) % 4          # offset mod 4 after the last value


_K_SIGMA = cdr_string("sigma")
_K_THRESHOLD = cdr_string("threshold")
_K_STATISTIC = cdr_string("statistic")
_K_STAT_THR = cdr_string("statistic_threshold")
#: ``level`` key and value then the ``onset`` key, by level
_K_LEVEL = tuple(cdr_string("level") + cdr_string(str(lv)) + cdr_string("onset") for lv in range(256))


class FleetStatuses:
    """The statuses of a :class:`~.monitor.Fleet`, their names and encodings."""

    def __init__(self, prefix: str, fleet, throttle):
        self.fleet, self.throttle = fleet, throttle
        self.rows = []                 # per actuator: {fault: _Row}
        self.filters = []              # per actuator: (key, name, hardware_id)
        for k, u in enumerate(fleet.units):
            rules = {}
            for r in u.det.rules:
                rules.setdefault(r.fault, r)
            hw = u.spec.hardware_id
            self.rows.append({f: _Row((k, f), f"{prefix}: {u.spec.name} {r.label}", hw, r)
                              for f, r in rules.items()})
            self.filters.append(((k, ""), f"{prefix}: {u.spec.name} filter", hw))
        self._memo: dict = {}

    def _fvm(self, x) -> bytes:
        """:func:`_fv` memoised (values that repeat: thresholds, an alarm's onset)."""
        if x != x:
            return _V_NAN
        b = self._memo.get(x)
        if b is None:
            if len(self._memo) > 1024:
                self._memo.clear()
            b = self._memo[x] = _fv(x)
        return b

    # ------------------------------------------------------------ per sample
    def sample(self, t_ns: int, outcomes, encode: bool = True):
        """Offer every status of one sample's outcomes (stamp ``t_ns``) to the throttle;
        → (the ``fdi/status`` CDR bytes, or None when not ``encode``; the keys whose level
        changed: publish those on /diagnostics now)."""
        offer = self.throttle.offer
        units = self.fleet.units
        ts = t_ns / 1e9
        changed = []
        parts = [b""]
        ap = parts.append
        count = r = 0
        for oc in outcomes:
            k = oc.index
            if oc.statuses is None:            # rejected: the filter status says why
                key, name, hw = self.filters[k]
                lv = oc.level
                if offer(key, lv, ts, message=oc.problem, payload=oc.problem):
                    changed.append(key)
                if encode:
                    ap(LEVEL_OCTETS[r][lv])
                    ap(cdr_string(name))
                    ap(cdr_string(oc.problem))
                    ap(cdr_string(hw))
                    ap(b"\x01\x00\x00\x00")
                    ap(cdr_string("level"))
                    ap(cdr_string_last(str(lv)))
                    r = 2
                    count += 1
                continue
            key = self.filters[k][0]
            if offer(key, 0, ts, message="filtering"):
                changed.append(key)
            rows = self.rows[k]
            ep = (units[k].epoch_ns or 0) / 1e9
            for s in oc.statuses:
                row = rows[s.fault]
                lv = s.level
                if offer(row.key, lv, ts, s.statistic, s.estimate, s.message, s):
                    changed.append(row.key)
                if not encode:
                    continue
                if s.values:                   # the rule's own values: the generic path
                    ap(LEVEL_OCTETS[r][lv])
                    b, r = _generic(self.fault_fields(k, s))
                    ap(b)
                    count += 1
                    continue
                kind = row.kind
                if kind in ("load_baseline", "level") and math.isfinite(s.bound):
                    bound = s.bound
                elif kind in ("threshold", "rebase", "vector"):
                    bound = s.threshold * s.sigma
                else:
                    bound = s.threshold
                ap(LEVEL_OCTETS[r][lv])
                ap(row.name_b)
                ap(cdr_string(s.message))
                ap(row.head_b)
                for x, kb in ((s.estimate, _K_SIGMA), (s.sigma, _K_THRESHOLD), (bound, _K_STATISTIC),
                              (s.statistic, _K_STAT_THR)):
                    if x != x:
                        ap(_V_NAN)
                    else:
                        v = repr(float(x))
                        n = len(v)
                        ap(_LEN[n] + v.encode() + _TAIL[n & 3] if n < 64 else cdr_string(v))
                    ap(kb)
                ap(self._fvm(s.threshold))
                ap(_K_LEVEL[lv])
                ap(_V_NAN if s.onset is None else self._fvm(ep + s.onset))
                ap(row.tail_b)
                r = row.r
                count += 1
        if not encode:
            return None, changed
        sec, nsec = divmod(t_ns, 1_000_000_000)
        parts[0] = array_head(sec, nsec, count)
        return b"".join(parts), changed

    def fault_fields(self, k, s, level=None, message=None) -> tuple:
        """(level, name, message, hardware_id, [(key, value str)]) of actuator ``k``'s fault
        status ``s``: ``nodes.cdr.encode_array``'s form, the values of the detector node."""
        row = self.rows[k][s.fault]
        lv = s.level if level is None else level
        ep = (self.fleet.units[k].epoch_ns or 0) / 1e9
        onset = _NAN if s.onset is None else ep + s.onset
        pairs = [("estimate", s.estimate), ("sigma", s.sigma), ("threshold", fault_bound(row.rule, s)),
                 ("statistic", s.statistic), ("statistic_threshold", s.threshold),
                 ("level", str(lv)), ("onset", onset), ("param", s.param), ("rule", row.kind)]
        pairs += list(s.values.items())
        return (int(lv), row.name, s.message if message is None else message,
                self.filters[k][2], [(a, v if isinstance(v, str) else repr(float(v))) for a, v in pairs])

    # ------------------------------------------------------------ /diagnostics
    def offer_stale(self, t: float, text: str) -> list:
        """A STALE sample (node-clock stamp ``t``, message ``text``) of every status; → the
        keys whose level changed. Each keeps its latest decision for the values."""
        th = self.throttle
        changed = []
        for k, rows in enumerate(self.rows):
            keys = [row.key for row in rows.values()] + [self.filters[k][0]]
            for key in keys:
                if th.offer(key, STALE, t, message=text,
                            payload=th.payload(key) if key in th else None):
                    changed.append(key)
        return changed

    def diagnostics(self, keys) -> list:
        """The /diagnostics statuses of ``keys`` (``encode_array``'s form): the throttle's
        level (the worst of the window) and message, the latest sample's values with
        ``level`` = the published level, the episode's values (``StatusThrottle.report``)
        and, for a filter status, the actuator's counters."""
        th = self.throttle
        out = []
        for key in keys:
            if key not in th:
                continue
            k, fault = key
            lv, msg, extra = th.report(key)
            extra = [(a, v if isinstance(v, str) else repr(float(v))) for a, v in extra]
            s = th.payload(key)
            if fault == "":
                _, name, hw = self.filters[k]
                c = self.fleet.units[k].counts
                out.append((lv, name, msg, hw, [("level", str(lv))] + extra
                            + [(n, str(v)) for n, v in c.items()]))
            elif s is None:                   # STALE before any decision
                out.append((lv, self.rows[k][fault].name, msg, self.filters[k][2],
                            [("level", str(lv))] + extra))
            else:
                f = self.fault_fields(k, s, lv, msg)
                out.append(f[:4] + (f[4] + extra,))
        return out


def _generic(fields):
    """The CDR bytes of one status after its level octet (and the offset mod 4 after it)."""
    from ..nodes.cdr import encode_array

    b = encode_array(0, 0, [fields])
    body = b[len(array_head(0, 0, 1)) + 4:]     # after the head and the level octet + pad
    last_v = fields[4][-1][1].encode() if fields[4] else b""
    return body, (len(last_v) + 1) % 4 if fields[4] else 0
