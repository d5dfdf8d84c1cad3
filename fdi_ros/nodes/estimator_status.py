"""The estimator node's ``/diagnostics`` status, built from its counters (ROS-free).

``filter_status`` decides the level and the one-line message: ERROR when the NIS divergence
guard re-initialised the filter since the last report; WARN for measurements or commands not
used since the last report (each reason named), or when nothing subscribes to the estimate
topic (a dead or missing detector: dashboards would otherwise keep its last level); OK
otherwise. The KeyValues are every counter, the pairing identity (``unaccounted``, 0) and the
filter statistics.
"""
from __future__ import annotations

import math

OK, WARN, ERROR = 0, 1, 2

#: counters whose increase since the last report makes the status WARN
PROBLEMS = ("rejected", "out_of_order", "duplicates", "commands_held", "no_command",
            "future_stamps", "stale_stamps", "gaps", "missing_samples", "commands_stale",
            "commands_future")

#: the counters published, in order (old names kept for dashboards)
COUNTERS = ("measurements", "processed", "rejected", "out_of_order", "duplicates",
            "time_jump_resets", "service_resets", "guard_trips", "commands_held", "no_command",
            "future_stamps", "stale_stamps", "gaps", "missing_samples", "missing_in_jumps", "commands",
            "commands_stale", "commands_future", "commands_late", "commands_replaced")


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
