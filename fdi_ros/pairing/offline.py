"""The offline side of the pairing: a recorded stream through the same StreamPairer as the node.

``pair_offline(messages)`` feeds ``(kind, t_ns, payload)`` messages (``"m"`` measurement
with ``payload = (values, valid)``, ``"c"`` command with the command value) in their
recorded order, then flushes, and collects what the node would step: per paired measurement
its stamp, values and final command, plus the timeline starts. No clock ticks: offline, a
command is final only when a later one arrives or the stream ends, which is what the node
does whenever the command stream is not silent for ``pairing_timeout``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .events import DROP, FINAL, RESET, STEP
from .pairer import StreamPairer


@dataclass
class PairedStream:
    t_ns: list = field(default_factory=list)        # stamp of each paired measurement
    values: list = field(default_factory=list)      # its values (the measurement payload)
    u: list = field(default_factory=list)           # its final command (None: no command)
    starts: list = field(default_factory=list)      # (index into t_ns, epoch_ns, why)
    dropped: list = field(default_factory=list)     # (t_ns, reason)
    counts: dict = field(default_factory=dict)


def pair_offline(messages, pairer: StreamPairer) -> PairedStream:
    """Pair a recorded stream; ``no_command`` measurements are kept with ``u`` None (as the
    filter rejects them), every other drop is left out and listed in ``dropped``."""
    out = PairedStream()
    index = {}                                       # t_ns -> position of its STEP (open ones)

    def take(events):
        for ev in events:
            kind = ev[0]
            if kind == STEP:
                index[ev[1]] = len(out.t_ns)
                out.t_ns.append(ev[1])
                out.values.append(ev[2])
                out.u.append(ev[3])
            elif kind == FINAL:
                k = index.pop(ev[1], None)
                if k is not None:
                    out.u[k] = ev[2]
            elif kind == RESET:
                out.starts.append((len(out.t_ns), ev[1], ev[2]))
            elif kind == DROP:
                if ev[3] == "no_command":
                    out.t_ns.append(ev[1])
                    out.values.append(ev[2])
                    out.u.append(None)
                else:
                    out.dropped.append((ev[1], ev[3]))

    for kind, t_ns, payload in messages:
        if kind == "m":
            values, valid = payload
            take(pairer.measurement(t_ns, values, valid))
        else:
            take(pairer.command(t_ns, payload))
    take(pairer.flush())
    out.counts = dict(pairer.counts)
    return out
