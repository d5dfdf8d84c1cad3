"""What the stream pairer emits, and the counters it keeps.

Events are plain tuples (cheap at 2 kHz), in the order they must be applied:

- ``(STEP, t_ns, item, u)``: step the filter with the measurement ``item`` at ``t_ns`` and the
  command ``u`` (provisional: the latest known at or before t_ns; the step's prediction over
  (t_{k-1}, t_k] uses the command stored at t_{k-1}, so u only matters from the next step on).
- ``(FINAL, t_ns, u, changed)``: the command of the measurement stepped at ``t_ns`` is final;
  ``changed``: it differs from the provisional one and replaces it (``ParameterEKF.set_input``)
  before the next step. Every STEP is followed by exactly one FINAL.
- ``(RESET, epoch_ns, why)``: a timeline starts at ``epoch_ns`` (``start``, ``service``,
  ``jump back``, ``jump ahead``, ``other timeline``): reset the filter; time counts from here.
- ``(DROP, t_ns, item, reason, text)``: the measurement is not used; ``reason`` is one of
  ``DROP_REASONS`` (also its counter).
- ``(NOTE, key, text)``: something to log (rate-limited by key by the caller).
"""
from __future__ import annotations

STEP, FINAL, RESET, DROP, NOTE = "step", "final", "reset", "drop", "note"

#: why a received measurement is not used (each a counter)
DROP_REASONS = ("duplicates", "out_of_order", "stale_stamps", "future_stamps", "no_command",
                "malformed", "reset_discarded")
#: why a received command is not used (each a counter)
COMMAND_REJECTS = ("commands_stale", "commands_future")


def new_counters() -> dict:
    """The pairer's counters, all zero. Identity (``unaccounted`` = 0 at every moment):
    measurements = paired + Σ DROP_REASONS + waiting; and, for a stream whose only fault is
    loss, sent = measurements + missing_samples (the stamps skipped by a gap, or by a forward
    jump past max_gap: those also in ``missing_in_jumps``)."""
    c = dict(measurements=0, paired=0)
    c.update({k: 0 for k in DROP_REASONS})
    c.update(gaps=0, missing_samples=0, missing_in_jumps=0, time_jump_resets=0, commands=0, commands_held=0,
             commands_replaced=0, commands_late=0)
    c.update({k: 0 for k in COMMAND_REJECTS})
    return c
