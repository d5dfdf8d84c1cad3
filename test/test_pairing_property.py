"""Property tests of the StreamPairer (hypothesis, fixed seed): after any disturbance, a clean
segment of at least 1 s is paired exactly as offline.

A disturbance is any sequence of: replays of other timelines (random interleaving of the two
streams, drops, duplicates), stale and future stray stamps on either stream, malformed and
header-less measurements, commands alone, and ``reset``. Then a clean segment of 100–160
samples (T = 10 ms) on its own timeline arrives in a random interleaving (each stream in
order, the other up to 15 messages early or late). Its pairing must equal the offline pairing
of the clean segment alone, with the timeline starting at its first measurement; and at
every moment measurements = paired + dropped + waiting. Strays are kept 2 s away from the
clean segment's stamps: a message that continues the next timeline is indistinguishable from
its data (docs/PAIRING.md).
"""
from __future__ import annotations

import math
import random

from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from _pairing_streams import S, T_NS, interleave, offline, pairer, pairs, replay

CLEAN = 500 * S                      # the clean segment's base stamp
BASES = [0, 3 * S, 40 * S, 200 * S, 3600 * S]   # the disturbance timelines

op = st.one_of(
    st.tuples(st.just("seg"), st.sampled_from(BASES), st.integers(1, 120), st.integers(0, 10**6),
              st.floats(0, 0.2), st.floats(0, 0.1)),
    st.tuples(st.just("stray_m"), st.integers(-10**6, 10**6)),
    st.tuples(st.just("stray_c"), st.integers(-10**6, 10**6)),
    st.tuples(st.just("bad_m"), st.integers(-10**6, 10**6)),
    st.tuples(st.just("empty"),),
    st.tuples(st.just("cmds"), st.sampled_from(BASES), st.integers(1, 60)),
    st.tuples(st.just("reset"),),
)


def far(t_ns):
    """A stray stamp kept 2 s away from the clean segment (and non-negative)."""
    t = abs(int(t_ns)) * 10_000_000 // 1000        # up to ~10^4 s
    if CLEAN - 2 * S <= t <= CLEAN + 4 * S:
        t += 10 * S
    return t


def disturbance(ops):
    out = []
    for o in ops:
        kind = o[0]
        if kind == "seg":
            _, base, n, sd, p_drop, p_dup = o
            rng = random.Random(sd)
            msgs = interleave(replay(base, n, tag=-1000.0 - sd % 97), rng, lag=rng.randint(1, 20))
            for m in msgs:
                if rng.random() < p_drop:
                    continue
                out.append(m)
                if rng.random() < p_dup:
                    out.append(m)
        elif kind == "stray_m":
            out.append(("m", far(o[1]), ((1.0, 2.0), True)))
        elif kind == "stray_c":
            out.append(("c", far(o[1]), -7.0))
        elif kind == "bad_m":
            out.append(("m", far(o[1]), ((math.nan, 1.0), False)))
        elif kind == "empty":
            out.append(("m", 0, ((math.nan, math.nan), False)))
        elif kind == "cmds":
            out += [("c", o[1] + k * T_NS, -3.0) for k in range(o[2])]
        else:
            out.append(("reset", 0, None))
    return out


def feed(p, msgs, got):
    for kind, t, v in msgs:
        if kind == "reset":
            p.reset()
            continue
        ev = p.measurement(t, v[0], v[1]) if kind == "m" else p.command(t, v)
        got.extend(ev)
        assert p.unaccounted() == 0


def collect(events, lo, hi):
    """(t_ns, final u) of the STEPs with lo <= t <= hi, and the RESET epochs in that range."""
    steps, order, resets = {}, [], []
    for ev in events:
        if ev[0] == "step" and lo <= ev[1] <= hi:
            order.append(ev[1])
            steps[ev[1]] = ev[3]
        elif ev[0] == "final" and lo <= ev[1] <= hi:
            steps[ev[1]] = ev[2]
        elif ev[0] == "reset" and lo <= ev[1] <= hi:
            resets.append(ev[1])
        elif ev[0] == "drop" and ev[3] == "no_command" and lo <= ev[1] <= hi:
            order.append(ev[1])
            steps[ev[1]] = None
    return [(t, steps[t]) for t in order], resets


@seed(19)
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ops=st.lists(op, min_size=0, max_size=12), n=st.integers(100, 160),
       sd=st.integers(0, 10**6), lag=st.integers(1, 15))
def test_clean_segment_after_any_disturbance_is_paired_as_offline(ops, n, sd, lag):
    p = pairer()
    got = []
    feed(p, disturbance(ops), got)
    clean = replay(CLEAN, n, tag=0.0)
    feed(p, interleave(clean, random.Random(sd), lag=lag), got)
    got.extend(p.flush())
    assert p.unaccounted() == 0 and p.waiting == 0
    seg, resets = collect(got, CLEAN, CLEAN + n * T_NS)
    ref = offline(clean)
    assert seg == pairs(ref)
    assert resets == [CLEAN]


@seed(20)
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(100, 200), sd=st.integers(0, 10**6), lag=st.integers(1, 15),
       strays=st.lists(st.tuples(st.sampled_from("mcdx"), st.integers(0, 10**6),
                                 st.integers(-10**5, 10**5)), max_size=12))
def test_same_timeline_with_strays_duplicates_and_drops(n, sd, lag, strays):
    """On one timeline: implausible strays (further back than jump_threshold, further ahead
    than max_gap), exact duplicates and lost messages anywhere; every delivered measurement is
    paired as the offline pairing of the delivered clean messages (strays come after the
    first measurement: before it, nothing tells a stray from the start of the timeline)."""
    rng = random.Random(sd)
    clean = replay(CLEAN, n, tag=0.0)
    lost = {i for i in range(len(clean)) if rng.random() < 0.03 and i > 1}
    delivered = [m for i, m in enumerate(clean) if i not in lost]
    msgs = interleave(delivered, rng, lag=lag)
    for idx, (kind, pos, off) in enumerate(strays):
        # after the first measurement: a stray before anything else would be the timeline
        first = next(i for i, m in enumerate(msgs) if m[0] == "m")
        at = max(pos % (len(msgs) + 1), first + 1)
        if kind == "d" and msgs:                       # an exact duplicate, right after
            at = max(at, 1)
            msgs.insert(at, msgs[at - 1])
            continue
        # 10 s apart: two strays that continue each other are a timeline, not strays
        t = CLEAN + (-(S + idx * 10 * S + abs(off) * 10_000) if off < 0 else
                     2 * S + n * T_NS + idx * 10 * S + off * 10_000)
        msgs.insert(at, ("m", t, ((9.0, 9.0), True)) if kind in "mx" else ("c", t, -9.0))
    p = pairer()
    got = []
    feed(p, msgs, got)
    got.extend(p.flush())
    assert p.unaccounted() == 0
    seg, resets = collect(got, CLEAN, CLEAN + n * T_NS)
    ref = offline(sorted_by_stream(delivered))
    assert seg == pairs(ref) and len(resets) == 1


def sorted_by_stream(msgs):
    """The delivered messages in recorded order (stamp, measurement before command)."""
    return sorted(msgs, key=lambda m: (m[1], m[0] != "m"))
