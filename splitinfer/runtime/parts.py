"""The coordinator's parts, built once its swarm is open, each given only the parts it calls.

Who calls whom (every arrow a constructor argument; events flow back through the pump's
consumers and :meth:`~splitinfer.runtime.membership.Membership.on_lost`):

- the event pump waits on the swarm; what it takes goes to :class:`~splitinfer.runtime.handlers.Messages`,
  ended processes to membership, and its idle turn to recovery;
- :class:`~splitinfer.runtime.handshake.Handshake` configures workers; membership configures a
  joiner through it and reads its answer;
- :class:`~splitinfer.runtime.entry.SlotEntry` enters slots for the two slot loops and loads
  grown layer sets for recovery;
- the slot loops (:mod:`~splitinfer.runtime.slots`, :mod:`~splitinfer.runtime.online`) plan,
  enter and inject, through the capture and the clock's injector
  (:mod:`~splitinfer.runtime.injectors`);
- every part records into the session's records, which the coordinator reads back.
"""
from __future__ import annotations

from dataclasses import dataclass

from splitinfer.runtime.dilation import WorkerClocks
from splitinfer.runtime.entry import SlotEntry
from splitinfer.runtime.handlers import Messages
from splitinfer.runtime.handshake import Handshake
from splitinfer.runtime.injectors import Capture, VirtualInjector, WallInjector
from splitinfer.runtime.membership import Membership
from splitinfer.runtime.online import OnlineSlots
from splitinfer.runtime.pump import EventPump
from splitinfer.runtime.recovery import Recovery
from splitinfer.runtime.slots import SlotLoop


@dataclass(frozen=True)
class Parts:
    handshake: Handshake
    membership: Membership
    entry: SlotEntry
    recovery: Recovery
    virtual: VirtualInjector
    slots: SlotLoop
    online: OnlineSlots


def build_parts(conf, swarm, hosts, faults, records, assets, dilation, hooks, kinds: list) -> Parts:
    """The parts over an open ``swarm`` and its ``hosts``; ``records``, ``assets`` and
    ``dilation`` outlive them (they are the coordinator's from its start)."""
    pump = EventPump(swarm, faults)
    handshake = Handshake(swarm, pump, assets, records, dilation, conf, hooks)
    membership = Membership(swarm, pump, handshake, faults, hooks, kinds)
    entry = SlotEntry(swarm, pump, membership, hosts, records, hooks)
    capture = Capture(swarm, records, assets)
    recovery = Recovery(swarm, pump, membership, entry, records, capture, assets, len(kinds))
    clocks = WorkerClocks(swarm, pump, membership.alive)
    wall = WallInjector(pump, records, capture, dilation, conf.slot_timeout_s)
    virtual = VirtualInjector(swarm, pump, records, capture, conf.slot_timeout_s)
    membership.on_lost(recovery.lost)
    membership.on_lost(virtual.drop)
    messages = Messages(swarm, records, assets, dilation, membership, handshake, entry, recovery, virtual, clocks,
                        hooks)
    pump.connect(messages.handle, membership.exited, recovery.recover_pending)
    slots = SlotLoop(membership, entry, records, assets, dilation, clocks, wall, virtual, hooks)
    online = OnlineSlots(pump, membership, entry, records, assets, dilation, clocks, capture, wall, hooks)
    return Parts(handshake, membership, entry, recovery, virtual, slots, online)
