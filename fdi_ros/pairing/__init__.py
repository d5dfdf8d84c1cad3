"""Pairing of a measurement stream with its command stream, shared by the node and offline code.

The estimator needs, for each measurement y_k stamped t_k, the command u in force at t_k
(the latest command stamped at or before t_k, held zero-order as the plant holds it). Online
the two topics are separate DDS streams that arrive in any interleaving, can lose, repeat or
mis-stamp messages, and can jump to another timeline (a looped bag, a new bag, a clock jump);
offline a bag is read in its recorded order. :class:`StreamPairer` is the one state machine
for both: it takes measurements and commands with their stamps plus a clock tick and emits
steps (with a provisional command), final commands, timeline resets and counted drops. The
node (``nodes/estimator.py``) feeds it as messages arrive; ``pair_offline`` (used by
``bagio.actuator_bag.read_actuator_bag``) feeds it a bag's messages in order, so the online
and offline pairings are the same code. Design: docs/PAIRING.md. ROS-free.
"""
from .config import PairingConfig
from .events import DROP, FINAL, NOTE, RESET, STEP
from .offline import PairedStream, pair_offline
from .pairer import StreamPairer

__all__ = ["PairingConfig", "StreamPairer", "pair_offline", "PairedStream",
           "STEP", "FINAL", "RESET", "DROP", "NOTE"]
