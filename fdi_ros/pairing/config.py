"""The pairing window: the few numbers that bound what the stream pairer accepts as one timeline.

All times are seconds of message stamps (not arrival times), except ``pairing_timeout``,
which is measured on the caller's clock tick (the node passes a steady clock). Validated on
construction: each error names the parameter and says why.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class PairingConfig:
    #: T, the measurement sample time: a forward step of at least 1.5·T is a gap
    sample_time: float
    #: longest interval the filter predicts across (EKFConfig.max_gap; 0: no limit); a
    #: measurement further ahead can only start a new timeline
    max_gap: float = 1.0
    #: a stamp further back than this (either stream) is a stale message or a new timeline
    jump_threshold: float = 0.5
    #: a command stamped more than this ahead of both streams' latest stamps waits until the
    #: measurements reach it (a stray command cannot make later measurements' commands final)
    command_lead: float = 0.05
    #: command stream silent this long (caller's clock): the latest earlier command is held
    pairing_timeout: float = 0.1
    #: measurements waiting for their command beyond this are held (bounded memory)
    max_pending: int = 1000
    #: measurements continuing a candidate timeline that confirm it without the commands
    confirm: int = 2

    def __post_init__(self):
        for k in ("sample_time", "jump_threshold", "command_lead", "pairing_timeout"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v)):
                raise ValueError(f"pairing {k}: expected a number > 0 (seconds), got {v!r}")
        v = self.max_gap
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v >= 0 and math.isfinite(v)):
            raise ValueError(f"pairing max_gap: expected a number >= 0 (seconds, 0 = no limit), got {v!r}")
        for k in ("max_pending", "confirm"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"pairing {k}: expected an integer >= 1, got {v!r}")

    @property
    def gap_ns(self) -> float:
        """The smallest forward step counted as a gap (1.5·T), in ns."""
        return 1.5 * self.sample_time * 1e9
