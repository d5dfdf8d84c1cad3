"""Message streams for the pairing tests: replays of a timeline, interleavings, and the
offline reference (the same pairer over the clean messages in recorded order)."""
from __future__ import annotations

import math
import random

from fdi_ros.pairing import PairingConfig, StreamPairer, pair_offline

T_NS = 10_000_000
S = 1_000_000_000


def pairer(**kw):
    return StreamPairer(PairingConfig(sample_time=0.01, **kw), valid=math.isfinite)


def replay(base_ns, n, tag=0.0, every=1):
    """One timeline as a bag replays it: measurement k, then its command (value tag + k)."""
    out = []
    for k in range(n):
        t = base_ns + k * T_NS
        out.append(("m", t, ((float(k), float(k)), True)))
        if k % every == 0:
            out.append(("c", t, tag + k))
    return out


def interleave(msgs, rng, lag=5):
    """Each stream in order, the other up to ``lag`` messages early or late."""
    ms = [m for m in msgs if m[0] == "m"]
    cs = [m for m in msgs if m[0] == "c"]
    out, i, j = [], 0, 0
    while i < len(ms) or j < len(cs):
        if j >= len(cs) or (i < len(ms) and (i - j < lag and (j - i >= lag or rng.random() < 0.5))):
            out.append(ms[i])
            i += 1
        else:
            out.append(cs[j])
            j += 1
    return out


def pairs(p, lo=None, hi=None):
    """(t_ns, u) of the paired measurements of a PairedStream with lo <= t_ns <= hi."""
    return [(t, u) for t, u in zip(p.t_ns, p.u)
            if (lo is None or t >= lo) and (hi is None or t <= hi)]


def offline(msgs, **kw):
    return pair_offline(msgs, pairer(**kw))


def shuffled(msgs, seed, lag=5):
    return interleave(msgs, random.Random(seed), lag)
