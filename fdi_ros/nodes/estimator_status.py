"""The estimator node's ``/diagnostics`` status, built from its counters (ROS-free).

``filter_status`` decides the level and the one-line message: ERROR when the NIS divergence
guard re-initialised the filter since the previous periodic report; WARN for measurements or
commands not used since then (each reason named), or when nothing subscribes to the estimate
topic (a dead or missing detector: dashboards would otherwise keep its last level); OK
otherwise. The node publishes it through a ``StatusThrottle``: a rise at once, and the worst
level of the period at the periodic publication. The KeyValues are every counter, the pairing identity (``unaccounted``, 0) and the
filter statistics.
"""
from __future__ import annotations

import math

OK, WARN, ERROR = 0, 1, 2

#: counters whose increase since the last report makes the status WARN
PROBLEMS = ("rejected", "out_of_order", "duplicates", "commands_held", "no_command",
            "future_stamps", "stale_stamps", "gaps", "missing_samples", "commands_stale",
            "commands_future")

#: the pairer's counters among them (``rejected`` is the node's own plus the pairer's
#: ``malformed``)
PAIRER_PROBLEMS = ("malformed",) + PROBLEMS[1:]

#: the counters published, in order (old names kept for dashboards)
COUNTERS = ("measurements", "processed", "rejected", "out_of_order", "duplicates",
            "time_jump_resets", "service_resets", "guard_trips", "commands_held", "no_command",
            "future_stamps", "stale_stamps", "gaps", "missing_samples", "missing_in_jumps", "commands",
            "commands_stale", "commands_future", "commands_late", "commands_replaced",
            "reset_discarded")


def filter_status(counts: dict, new: dict, *, guard: str, subscribers: int, local: bool,
                  estimate_topic: str, rate: float, nis_mean: float):
    """→ (level, message) of the filter status."""
    if new.get("guard_trips"):
        return ERROR, (f"filter diverged: NIS divergence guard tripped {new['guard_trips']} "
                       f"time(s) since last report ({guard}); filter re-initialised")
    parts = [f"{new[k]} {k.replace('_', ' ')}" for k in PROBLEMS if new.get(k)]
    if subscribers == 0 and not local:
        parts.append(f"no detector subscribed to {estimate_topic}")
    if parts:
        return WARN, "since last report: " + ", ".join(parts) if parts[0][0].isdigit() else parts[0]
    if counts["processed"] == 0:
        return OK, "waiting for measurements"
    return OK, f"filtering at {rate:.1f} Hz (stamps), mean NIS {nis_mean:.2f}"


def stats(stamps, nis, compute) -> tuple:
    """(rate from the stamps [Hz], mean NIS, mean compute [s]) over the windows; NaN if empty."""
    rate = math.nan
    if len(stamps) >= 2 and stamps[-1] > stamps[0]:
        rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e9)
    nis_mean = sum(nis) / len(nis) if nis else math.nan
    comp = sum(compute) / len(compute) if compute else math.nan
    return rate, nis_mean, comp


def status_pairs(node, c: dict, rate: float, nis_mean: float, comp: float, subs: int) -> list:
    """The status KeyValues (key, value) of an estimator node (read, duck-typed)."""
    nis, stamps, local = node.nis, node.stamps, node.local_copies
    pairs = [("preset", node.config.preset), ("model", node.config.model)]
    pairs += [(k, str(c[k])) for k in COUNTERS]
    pairs += [("pending", str(node.pairer.waiting)), ("unaccounted", str(node.pairer.unaccounted())),
              ("update_rate", rate), ("nis_mean", nis_mean), ("nis_last", nis[-1] if nis else math.nan),
              ("compute_ms_mean", comp * 1e3), ("compute_ms_max", node.compute_max * 1e3),
              ("estimate_subscribers", str(subs)),
              ("last_stamp", stamps[-1] / 1e9 if stamps else math.nan),
              ("last_problem", node.pairer.last_problem), ("scheduling", node.sched),
              ("intra_process", node.local_state)]
    if local is not None:   # estimates handed over to the pair's detector; their DDS copies
        pairs += [("intra_process_handed", str(node.n_handed)),
                  ("intra_process_copies_skipped", str(local.skipped)),
                  ("intra_process_copies_lost", str(local.lost))]
    return pairs
