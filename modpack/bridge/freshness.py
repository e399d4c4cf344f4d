"""Is a command fresh? Replayed, reordered, stale and foreign commands are refused here, for
each command stream, before the safety gate looks at its values.

The backpack and the robot PC may be two machines whose monotonic clocks have nothing in
common, so a command's age cannot be `now - stamp`. Instead, for each sender (the bus names
it: `Message.source`), the bridge keeps the smallest `arrival - stamp` it has seen: that is the
clock offset between the two machines plus the fastest delivery. A command's age is how much
later than that it arrived. The reference may rise by `DRIFT` per second of arrivals (two
crystals drift apart by ~1e-5 s/s), so a clock drift never makes fresh commands look old.

- sequence: each sender's numbers only go up, by at most MAX_GAP (no loss is that large);
- age: at most `max_age` (bus.command_timeout) later than the fastest delivery seen;
- future: a command that claims to be more than FUTURE earlier than any before (a forged or
  wrapped stamp) is refused and does not move the reference;
- one commander: while a sender's commands keep coming (within `max_age`; a stale one counts,
  since its sender has not gone quiet), another sender's commands on the same stream are
  refused; a new one takes over once the first has gone quiet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

from modpack.bus.session import StreamStats

DRIFT = 1e-3  # s/s the reference offset may rise (100x a quartz clock's drift)
FUTURE = 1.0  # s, delivery this much faster than the fastest seen is not believable
MAX_GAP = StreamStats.MAX_GAP  # messages a sender's sequence may skip (the bus's own bound)
MAX_SENDERS = 64  # senders remembered per stream (the longest quiet is forgotten first)


@dataclass
class _Sender:
    last_seq: int
    offset: float  # s, the reference `arrival - stamp` (clock offset + fastest delivery)
    offset_at: float  # s, local arrival the reference was last moved at
    last_arrival: float


class CommandFreshness:
    """The freshness checks of one command stream (see the module docstring)."""

    def __init__(self, max_age: float):
        self.max_age = float(max_age)
        self._senders: dict[str, _Sender] = {}
        self._commander: Optional[str] = None

    def check(self, source: str, seq: int, stamp: float, arrival: float) -> Optional[str]:
        """None when the command is fresh (and then it is taken as the sender's latest), else
        why it is refused."""
        if not source:
            return "no sender named (not sent through modpack's bus)"
        if not math.isfinite(stamp):
            return "non-finite stamp"
        commander = self._senders.get(self._commander) if self._commander is not None else None
        if commander is not None and self._commander != source and arrival - commander.last_arrival <= self.max_age:
            return f"a second sender ({source}) while {self._commander} commands this stream"
        delay = arrival - stamp
        sender = self._senders.get(source)
        if sender is None:
            if len(self._senders) >= MAX_SENDERS:
                quiet = min((s for s in self._senders if s != self._commander), key=lambda s: self._senders[s].last_arrival)
                del self._senders[quiet]
            self._senders[source] = _Sender(seq, delay, arrival, arrival)
            self._commander = source
            return None
        if seq <= sender.last_seq:
            return f"replayed or out of order (seq {seq}, after {sender.last_seq})"
        if seq - sender.last_seq > MAX_GAP:
            return f"sequence jumps by {seq - sender.last_seq}"
        reference = sender.offset + DRIFT * (arrival - sender.offset_at)
        if delay < reference - FUTURE:
            return f"stamped {reference - delay:.1f} s ahead of the sender's clock"
        age = delay - reference
        if age > self.max_age:
            if source == self._commander:
                # Late, but in sequence: the commander still sends. A host that held the bridge
                # (its receiving thread) past max_age delivers the commander's queued commands
                # all at once, all stale; were the commander taken for quiet, the next sender
                # would take the stream over (a replayed capture under another name did, in a
                # loaded `make test`, and moved the arm 0.18 rad toward the captured pose).
                sender.last_seq, sender.last_arrival = seq, arrival
            return f"stale: {age * 1e3:.0f} ms old"
        sender.offset, sender.offset_at = min(reference, delay), arrival
        sender.last_seq, sender.last_arrival = seq, arrival
        self._commander = source
        return None
