"""The StreamPairer on the measured failures of issue 19 (ROS-free, no timing).

Each case feeds a stream with one kind of bad message and checks that the clean part around
it is paired exactly as the offline pairing of the clean messages alone (the same pairer over
the clean bag in recorded order), that the bad message is counted by its reason, and that the
identity measurements = paired + dropped + waiting holds. Also: the loss accounting under a
10,000-message burst (sent = received + missing_samples, received = paired + dropped).
"""
from __future__ import annotations

import random

import pytest

from _pairing_streams import S, T_NS, offline, pairer, pairs, replay, shuffled
from fdi_ros.pairing import PairingConfig, StreamPairer, pair_offline


def run(msgs, **kw):
    p = pairer(**kw)
    out = pair_offline(msgs, p)
    assert p.unaccounted() == 0 and p.waiting == 0
    return out, p


def test_clean_replay_in_any_order_equals_offline():
    msgs = replay(0, 300)
    ref = offline(msgs)
    assert pairs(ref) == [(k * T_NS, float(k)) for k in range(300)]
    for seed in range(5):
        got, p = run(shuffled(msgs, seed))
        assert pairs(got) == pairs(ref) and p.counts["commands_held"] == 0


def test_one_stale_command_between_replays():
    """Set A, one command stamped 1.0 s, set A again, then B at 2 s… : every replay pairs
    exactly as offline; the stray is counted, it never moves the timeline."""
    a, b = replay(0, 300, tag=1000.0), replay(0, 300, tag=2000.0)
    stray = [("c", 1 * S, -5.0)]
    for seed in (None, 0, 1):
        ab = b if seed is None else shuffled(b, seed)
        got, p = run(a + stray + ab + replay(0, 300, tag=3000.0))
        assert len(got.starts) == 3
        i0, i1 = got.starts[1][0], got.starts[2][0]
        assert list(zip(got.t_ns[i0:i1], got.u[i0:i1])) == pairs(offline(b))
        assert list(zip(got.t_ns[i1:], got.u[i1:])) == pairs(offline(replay(0, 300, tag=3000.0)))
        assert p.counts["commands_stale"] == 1 and p.counts["time_jump_resets"] == 2


def test_command_one_hour_ahead_mid_run():
    msgs = replay(0, 300)
    bad = msgs[:301] + [("c", 3600 * S, 99.0)] + msgs[301:]
    got, p = run(bad)
    assert pairs(got) == pairs(offline(msgs)) and p.counts["commands_future"] == 1
    assert len(got.starts) == 1


def test_commands_only_then_a_replay():
    cmds = [("c", k * T_NS, -1.0) for k in range(200)]
    for seed in (None, 0, 1):
        msgs = replay(0, 300) if seed is None else shuffled(replay(0, 300), seed)
        got, p = run(cmds + msgs)
        assert pairs(got) == pairs(offline(replay(0, 300)))      # 300 of 300


@pytest.mark.parametrize("where", [20, 150])
def test_headerless_empty_joint_state(where):
    """Stamp 0, no values: rejected as malformed, no filter reset, the rest as offline."""
    msgs = replay(0, 300)
    bad = msgs[: 2 * where] + [("m", 0, ((float("nan"),) * 2, False))] + msgs[2 * where:]
    got, p = run(bad)
    assert pairs(got) == pairs(offline(msgs)) and len(got.starts) == 1
    assert p.counts["malformed"] == 1 or where == 0


@pytest.mark.parametrize("offset_ms", [-100, 100, -600, 600, 5000])
def test_one_measurement_off_by(offset_ms):
    """One measurement stamped 0.1 s (or 0.6 s, 5 s) late or early: dropped and counted."""
    msgs = replay(0, 300)
    k = 150
    wrong = ("m", k * T_NS + offset_ms * 1_000_000, ((1.0, 1.0), True))
    bad = msgs[: 2 * k] + [wrong] + msgs[2 * k:]
    got, p = run(bad)
    assert pairs(got) == pairs(offline(msgs)) and len(got.starts) == 1
    dropped = {r for _, r in got.dropped}
    assert dropped == ({"out_of_order"} if offset_ms == -100 else
                       {"stale_stamps"} if offset_ms < 0 else {"future_stamps"})


def test_loop_seam_never_drops_a_loop():
    """Looped replay where the next loop's first measurements arrive before the previous
    loop's last command: every loop paired, each exactly as offline."""
    loops = [replay(0, 300, tag=1000.0 * n) for n in range(4)]
    msgs, carry = [], None
    for n, loop in enumerate(loops):
        part = list(loop)
        if carry is not None:     # the previous loop's last command, after 3 measurements
            at = [i for i, m in enumerate(part) if m[0] == "m"][2] + 1
            part = [m for m in part[:at] if m[0] == "m"] + [carry] + \
                [m for m in part[:at] if m[0] == "c"] + part[at:]
        if n < 3:
            carry = part.pop()
        msgs += part
    got, p = run(msgs)
    assert len(got.starts) == 4
    bounds = [s[0] for s in got.starts] + [len(got.t_ns)]
    for i in range(4):
        seg = list(zip(got.t_ns[bounds[i]:bounds[i + 1]], got.u[bounds[i]:bounds[i + 1]]))
        assert seg == pairs(offline(loops[i])), i
    assert p.counts["no_command"] == 0 and p.counts["commands_held"] == 0


def test_loop_seam_commands_first_and_measurements_first():
    for seed in range(6):
        rng = random.Random(seed)
        msgs = []
        for n in range(3):
            msgs += shuffled(replay(0, 200, tag=100.0 * n), rng.randrange(1000), lag=8)
        got, p = run(msgs)
        assert len(got.starts) == 3, seed
        for i in range(3):
            lo = got.starts[i][0]
            hi = got.starts[i + 1][0] if i < 2 else len(got.t_ns)
            seg = list(zip(got.t_ns[lo:hi], got.u[lo:hi]))
            ref = pairs(offline(replay(0, 200, tag=100.0 * i)))
            assert seg == ref, (seed, i)
        assert p.counts["no_command"] == 0


def test_reset_clears_all_pairing_state():
    p = pairer()
    for kind, t, v in replay(0, 100) + [("c", 50 * S, 1.0), ("m", 10 * S, ((0.0, 0.0), True))]:
        (p.measurement if kind == "m" else p.command)(t, v[0] if kind == "m" else v)
    assert p.m_cand and p.c_cand and p.epoch_ns == 0
    p.reset()
    assert not (p.m_cand or p.c_cand or p.pending or p.cmds.ts) and p.h_m is None
    got = pair_offline(replay(3 * S, 150, tag=7.0), p)
    assert pairs(got) == pairs(offline(replay(3 * S, 150, tag=7.0)))
    assert got.starts[0][1:] == (3 * S, "service")


def test_loss_accounting_under_a_burst():
    """10,020 measurements sent with their commands; a shallow queue loses most of them in
    runs: every sent measurement is paired, dropped with a reason, or missing in a gap."""
    rng = random.Random(3)
    sent = replay(0, 10_020)
    kept, k = [], 0
    while k < len(sent):                           # queue overflows: runs of 1..90 lost
        if rng.random() < 0.02:
            k += 2 * rng.randint(1, 90)
        else:
            kept += sent[k:k + 2]
            k += 2
    kept += sent[-2:] if kept[-1] != sent[-1] else []
    i = next(i for i in range(500, len(kept)) if kept[i][0] == "m")
    kept.insert(i, kept[i])                        # a repeated measurement
    p = pairer()
    pair_offline(kept, p)
    c = p.counts
    received = sum(1 for m in kept if m[0] == "m")
    assert c["measurements"] == received
    dropped = sum(c[r] for r in ("duplicates", "out_of_order", "stale_stamps", "future_stamps",
                                 "no_command", "malformed"))
    assert c["paired"] + dropped == received and p.unaccounted() == 0
    assert c["measurements"] - c["duplicates"] + c["missing_samples"] == 10_020
    assert c["gaps"] > 100 and c["time_jump_resets"] == 0 and c["duplicates"] == 1
    print(f"burst: sent 10020, received {received}, paired {c['paired']}, dropped {dropped}, "
          f"missing {c['missing_samples']} in {c['gaps']} gaps")


def test_burst_with_default_max_gap_counts_the_jumps_too():
    """Losses longer than max_gap reset the filter (it cannot predict across them), and
    their samples are still accounted for."""
    sent = replay(0, 10_020)
    kept = sent[:4000] + sent[6000:]               # 1000 samples (10 s) lost at once
    p = pairer()
    pair_offline(kept, p)
    c = p.counts
    assert c["time_jump_resets"] == 1
    assert c["paired"] == 9020 and p.unaccounted() == 0
    assert c["measurements"] + c["missing_samples"] == 10_020 and c["missing_in_jumps"] == 1000


def test_config_errors_name_the_parameter():
    for kw, needle in ((dict(sample_time=0.0), "sample_time"), (dict(sample_time=0.01, max_gap=-1),
                       "max_gap"), (dict(sample_time=0.01, max_pending=0), "max_pending"),
                       (dict(sample_time=0.01, jump_threshold=float("nan")), "jump_threshold")):
        with pytest.raises(ValueError, match=needle):
            PairingConfig(**kw)
    StreamPairer(PairingConfig(sample_time=0.01))
