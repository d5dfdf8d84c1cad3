"""How the detector node takes estimates in: decoding, batching, and which publisher it follows.

An estimate arrives as a typed ``DiagnosticArray``, as CDR bytes (``raw_cdr``: parsed in
Python, rclpy's deserialiser when they do not parse; ``decode_raw``) or, in the composed pair,
as the estimator's step result (``_common.decoded_estimate``). ``take_queued`` is the
``take_all`` batching: every message already queued on the subscription, in one executor
wake. The timeline rule: an estimate flagged ``reset``, a new ``epoch_ns`` (a restarted filter)
or a stamp going back resets the decision state (``reset_reason``), but only when it comes
from the publisher followed so far (the next DDS publication sequence number, ``pub_seq``) or
after that one was silent for ``FOREIGN_SILENCE`` (``follows``); otherwise it is another
publisher's timeline, not followed and counted, so it cannot cut a real alarm short.
"""
from __future__ import annotations

from ._common import decode_estimate, decode_estimate_cdr

#: a state-resetting estimate (reset flag, new epoch, stamp back) from a publisher other than
#: the one followed is followed only once that one has been silent this long (steady clock)
FOREIGN_SILENCE = 0.25


def pub_seq(info):
    """The DDS publication sequence number of a message's info (None if unknown)."""
    if not info:
        return None
    try:
        v = info["publication_sequence_number"]
    except (KeyError, TypeError, IndexError):
        v = getattr(info, "publication_sequence_number", None)
    return int(v) if v else None


def decode_raw(buf):
    """The decoded estimate of CDR bytes (``_common.decode_estimate``'s tuple, or None when
    the message is not an estimate); rclpy's deserialiser when the Python parser declines."""
    dec = decode_estimate_cdr(buf)
    if dec is False:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message
        dec = decode_estimate(deserialize_message(bytes(buf), DiagnosticArray))
    return dec


def take_queued(sub, handle, depth: int) -> None:
    """Hand every message already queued on ``sub`` (at most ``depth``) to ``handle(msg,
    info)``; stops at the first empty take (or when rclpy's internals do not allow one)."""
    for _ in range(depth):
        try:
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, sub.raw)
        except Exception:  # rclpy internals changed: one message per wake
            return
        if got is None:
            return
        handle(got[0], got[1] if len(got) > 1 else None)


def reset_reason(t_ns: int, reset: bool, epoch_ns, followed_epoch_ns, last_stamp) -> str:
    """Why this estimate starts a new timeline ('' if it does not): a new filter run (its first
    estimates may be lost while a restarted estimator's publisher matches, so the epoch is the
    reliable sign) or time going back."""
    if reset:
        return "filter restarted (reset flag)"
    if epoch_ns != followed_epoch_ns:
        return "new filter run (epoch)"
    if last_stamp is not None and t_ns < last_stamp:
        return "stamp went back"
    return ""


def follows(source, seq, followed_source, followed_seq, followed_rx, now: float) -> bool:
    """Whether a timeline-resetting estimate from ``source`` (``"local"`` or ``"dds"``, DDS
    sequence number ``seq``) is to be followed: it comes from the publisher followed so far, or
    that one has been silent ``FOREIGN_SILENCE`` (steady clock ``now`` vs ``followed_rx``)."""
    same = source == followed_source and (source == "local" or seq is None
                                          or followed_seq is None or seq == followed_seq + 1)
    quiet = followed_rx is None or now - followed_rx >= FOREIGN_SILENCE
    return same or quiet


def foreign_text(why: str, epoch_ns, t_ns: int, count: int) -> str:
    """The warning for an estimate of another publisher's timeline, not followed."""
    return (f"estimate of another publisher's timeline ignored ({why}, epoch {epoch_ns}, "
            f"stamp {t_ns / 1e9:.3f} s) while the followed one is live; {count} so far")
