"""Receive and transmit plumbing shared by the bench and the emulator.

:class:`Inbox` decodes, E2E-checks and keeps the newest value of every message with its receive
time; bad frames are counted by reason and dropped, never stored. :class:`Outbox` owns the alive
counters of the messages a node sends (every message with a COUNTER: E2E or alive counter only).
Neither starts a thread: the owner feeds frames in.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Final, NamedTuple

import can

from drivers.bus_errors import SendGuard
from drivers.errors import FrameRejected, ProtocolError, StaleDataError
from drivers.protocol import Codec, CounterCheck, Decoded, MessageSpec

# CANopen NMT
NMT_START: Final = 1
NMT_STOP: Final = 2
NMT_PRE_OPERATIONAL: Final = 128
NMT_RESET_NODE: Final = 129
NMT_RESET_COMMUNICATION: Final = 130
NMT_STATE_BOOTUP: Final = 0
NMT_STATE_STOPPED: Final = 4
NMT_STATE_OPERATIONAL: Final = 5
NMT_STATE_PRE_OPERATIONAL: Final = 127
SYNC_COUNTER_MAX: Final = 240


@dataclass(slots=True)
class RxStats:
    """Counts of what an :class:`Inbox` received, by outcome."""

    accepted: int = 0
    crc_errors: int = 0
    dlc_errors: int = 0
    counter_errors: int = 0
    lost_frames: int = 0  # gaps in the alive counter that lost frames explain
    unknown_frames: int = 0  # ids the DBC does not define
    ignored: int = 0  # known ids this node does not listen to (own echoes, other nodes' traffic)
    per_message: dict[str, int] = field(default_factory=dict)

    @property
    def rejected(self) -> int:
        return self.crc_errors + self.dlc_errors + self.counter_errors

    def as_dict(self) -> dict[str, int]:
        return {
            "accepted": self.accepted,
            "crc_errors": self.crc_errors,
            "dlc_errors": self.dlc_errors,
            "counter_errors": self.counter_errors,
            "lost_frames": self.lost_frames,
            "unknown_frames": self.unknown_frames,
            "ignored": self.ignored,
        }


class Sample(NamedTuple):
    """The newest accepted value of one message (a NamedTuple: one is built per received frame)."""

    values: Mapping[str, float]
    rx_time: float
    counter: int | None


_new = tuple.__new__  # a NamedTuple built from its fields' tuple, as the codec builds each Decoded


class Inbox:
    """Newest accepted value per message for the messages a node listens to.

    :param listen: names of the messages to accept; frames of other known ids are ignored.
    :param max_counter_step: see :class:`~drivers.protocol.CounterCheck`.
    """

    def __init__(self, codec: Codec, listen: Iterable[str], max_counter_step: int = 3) -> None:
        self.codec = codec
        self._listen = frozenset(codec.spec(name).frame_id for name in listen)
        self._counters = CounterCheck(max_counter_step)
        self._latest: dict[str, Sample] = {}
        self.stats = RxStats()

    def feed(self, msg: can.Message, now: float) -> Decoded | None:
        """Take one frame received at ``now``; return it decoded, or None if it was dropped."""
        if msg.arbitration_id not in self._listen or msg.is_extended_id:
            if msg.is_extended_id or self.codec.spec_by_id(msg.arbitration_id) is None:
                self.stats.unknown_frames += 1
            else:
                self.stats.ignored += 1
            return None
        try:
            decoded = self.codec.decode(msg)
            self._counters.check(decoded)
        except FrameRejected as rejected:
            if rejected.reason == "crc":
                self.stats.crc_errors += 1
            elif rejected.reason == "dlc":
                self.stats.dlc_errors += 1
            else:
                self.stats.counter_errors += 1
            return None
        except ProtocolError:
            self.stats.unknown_frames += 1
            return None
        self.stats.lost_frames = self._counters.lost_frames
        self.stats.accepted += 1
        name = decoded.spec.name
        self.stats.per_message[name] = self.stats.per_message.get(name, 0) + 1
        self._latest[name] = _new(Sample, (decoded.values, now, decoded.counter))  # no Python-level __new__
        return decoded

    def latest(self, name: str) -> Sample | None:
        return self._latest.get(name)

    def fresh(self, name: str, now: float, max_age_s: float) -> Sample:
        """The newest sample of ``name`` if it is at most ``max_age_s`` old.

        :raises StaleDataError: never received, or too old.
        """
        sample = self._latest.get(name)
        if sample is None:
            raise StaleDataError(f"{name}: no valid frame received yet")
        age = now - sample.rx_time
        if age > max_age_s:
            raise StaleDataError(
                f"{name}: newest valid frame is {age * 1e3:.1f} ms old (limit {max_age_s * 1e3:.1f} ms)"
            )
        return sample

    def forget(self) -> None:
        """Drop every stored value and counter state (after an NMT reset of the peer)."""
        self._latest.clear()
        self._counters.reset()


class Outbox:
    """Encodes and sends the messages of one node, keeping each counted message's counter (mod 2**length).

    Every send goes through ``guard`` (:class:`~drivers.bus_errors.SendGuard`): a full transmit
    queue drops that frame and counts it instead of raising into the control period.
    """

    def __init__(self, codec: Codec, bus: can.BusABC, node: str, guard: SendGuard | None = None) -> None:
        self.codec = codec
        self.bus = bus
        self.node = node
        self.guard = guard if guard is not None else SendGuard()
        self._counters: dict[str, int] = {}
        self._specs: dict[str, MessageSpec] = {spec.name: spec for spec in codec.sent_by(node)}
        self.sent = 0

    def frame(self, name: str, values: Mapping[str, float], timestamp: float = 0.0) -> can.Message:
        """Encode the next frame of ``name`` (advancing its counter) without sending it."""
        spec = self._specs.get(name)
        if spec is None:
            raise ProtocolError(f"node {self.node} does not send {name}")
        counter = None
        if spec.counter_modulo:
            counter = self._counters[name] = (self._counters.get(name, -1) + 1) % spec.counter_modulo
        return self.codec.encode(name, values, counter=counter, timestamp=timestamp)

    def send(self, name: str, values: Mapping[str, float], timestamp: float = 0.0) -> can.Message | None:
        """Encode and send the next frame of ``name``; None when the bus refused it (counted by the guard)."""
        msg = self.frame(name, values, timestamp)
        return msg if self.transmit(msg) else None

    def transmit(self, msg: can.Message) -> bool:
        """Send an already built frame (SYNC, SDO) through the guard; False if it was dropped."""
        if not self.guard.send(self.bus, msg):
            return False
        self.sent += 1
        return True

    def reset_counters(self) -> None:
        self._counters.clear()
