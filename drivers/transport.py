"""Opens python-can buses from explicit configuration: the only place that constructs a bus.

Never reads ``~/.canrc``, ``can.ini`` or ``CAN_*`` variables: what the station file says is what runs.
udp_multicast stays on this machine (the loopback interface) unless the bus names a network interface
(option ``network_interface``).
"""

from __future__ import annotations

import errno
import fcntl
import logging
import queue
import socket
import struct
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
from can.interfaces import virtual
from can.interfaces.virtual import VirtualBus

from drivers.errors import TransportError

logger = logging.getLogger(__name__)
#: Interfaces whose ``bitrate`` belongs to the bus, not to our host (they are software buses).
_NO_BITRATE = frozenset({"virtual", "udp_multicast", "socketcan"})
#: The bus option naming the network interface udp_multicast sends and listens on; without it, loopback.
NETWORK_INTERFACE = "network_interface"
LOOPBACK = "lo"
# Linux socket options the socket module does not name (linux/in.h, linux/in6.h, linux/sockios.h)
_IP_MULTICAST_ALL = 49
_IPV6_MULTICAST_ALL = 29
_SIOCGIFADDR = 0x8915
_IFF_MULTICAST = 0x1000


@dataclass(frozen=True, slots=True)
class BusConfig:
    """Which python-can interface and channel to open, and backend options passed through verbatim."""

    interface: str = "virtual"
    channel: str = "rudder-bench"
    bitrate: int = 1_000_000
    options: Mapping[str, Any] = field(default_factory=dict)

    @property
    def network_interface(self) -> str | None:
        """udp_multicast: the network interface its frames use (loopback unless the options name one)."""
        return (
            str(self.options.get(NETWORK_INTERFACE, LOOPBACK)) if self.interface == "udp_multicast" else None
        )

    def describe(self) -> str:
        options = {
            **self.options,
            **({NETWORK_INTERFACE: self.network_interface} if self.network_interface else {}),
        }
        extra = "".join(f" {k}={v}" for k, v in sorted(options.items()))
        return f"{self.interface}:{self.channel}{extra}"


def open_bus(config: BusConfig, **overrides: Any) -> can.BusABC:
    """Open the bus ``config`` names; ``overrides`` (e.g. ``preserve_timestamps``) win over options.

    udp_multicast goes through the network interface its options name, loopback by default (:func:`multicast_on`).

    :raises TransportError: with a one-line reason when the interface, channel or network interface cannot be opened.
    """
    kwargs: dict[str, Any] = dict(config.options)
    kwargs.update(overrides)
    kwargs.pop(NETWORK_INTERFACE, None)
    if config.interface not in _NO_BITRATE:
        kwargs.setdefault("bitrate", config.bitrate)
    if config.interface == "udp_multicast":
        kwargs.pop("receive_own_messages", None)  # not supported; it receives its own frames anyway
    elif NETWORK_INTERFACE in config.options:
        raise TransportError(
            f"cannot open CAN bus {config.describe()}: option {NETWORK_INTERFACE} is for "
            f"udp_multicast only ({config.interface} has its own channel)"
        )
    try:
        bus = can.Bus(interface=config.interface, channel=config.channel, ignore_config=True, **kwargs)
    except NotImplementedError:
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise TransportError(
            f"cannot open CAN bus {config.describe()}: python-can has no interface "
            f"{config.interface!r} (known: {known})"
        ) from None
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as error:
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        if (
            isinstance(error.__cause__, OSError) and error.__cause__.errno == errno.ENODEV
        ):  # udp_multicast's join
            reason += " (no route for multicast on this machine: ip route add 224.0.0.0/4 dev lo)"
        raise TransportError(f"cannot open CAN bus {config.describe()}: {reason}") from error
    if config.network_interface is not None:
        try:
            multicast_on(bus, config.network_interface)
        except (OSError, ValueError) as error:
            bus.shutdown()
            raise TransportError(f"cannot open CAN bus {config.describe()}: {error}") from None
    logger.info("CAN bus %s opened", config.describe())
    return bus


def multicast_socket(bus: can.BusABC) -> socket.socket:
    """The UDP socket under python-can's UdpMulticastBus (it keeps it private; a test pins where)."""
    return bus._multicast._socket  # type: ignore[attr-defined,no-any-return]


def multicast_on(bus: can.BusABC, name: str) -> None:
    """Send and hear the bus's multicast group on network interface ``name`` only (``lo``: this machine only).

    python-can's UdpMulticastBus (< 4.7 has no interface option) joins its group on the interface the routing
    table picks (the machine's NIC) and sends there, so its frames reach the local network, where another
    bench on the same group and port hears and answers them. Its socket leaves that membership here, joins
    on ``name``, sends through ``name`` (IP_MULTICAST_IF; looped back to this machine's listeners) and
    hears only the groups it joined itself (IP_MULTICAST_ALL off), not those another program joined on
    the NIC. Linux only, as socketcan. IPv4 multicast works on ``lo`` as it is; IPv6 needs the interface's
    MULTICAST flag (``ip link set lo multicast on``).

    :raises ValueError: no interface ``name`` on this machine, or an IPv6 group on one without MULTICAST.
    """
    sock, multicast = multicast_socket(bus), bus._multicast  # type: ignore[attr-defined]
    try:
        index = socket.if_nametoindex(name)
    except OSError:
        names = ", ".join(sorted(n for _, n in socket.if_nameindex()))
        raise ValueError(
            f"{NETWORK_INTERFACE} {name!r}: no such network interface here (have: {names})"
        ) from None
    if multicast.ip_version == 4:
        group = socket.inet_aton(multicast.group)
        sock.setsockopt(
            socket.IPPROTO_IP, socket.IP_DROP_MEMBERSHIP, group + struct.pack("@I", socket.INADDR_ANY)
        )
        mreqn = group + _ipv4_address(sock, name) + struct.pack("@i", index)  # struct ip_mreqn
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreqn)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, mreqn)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        sock.setsockopt(socket.IPPROTO_IP, _IP_MULTICAST_ALL, 0)
        return
    if not _interface_flags(name) & _IFF_MULTICAST:
        raise ValueError(
            f"{NETWORK_INTERFACE} {name!r}: IPv6 group {multicast.group} needs the interface's MULTICAST "
            f"flag (ip link set {name} multicast on), or use an IPv4 group such as 239.74.163.2"
        )
    group = socket.inet_pton(socket.AF_INET6, multicast.group)
    sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_LEAVE_GROUP, group + struct.pack("@I", 0))
    sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_JOIN_GROUP, group + struct.pack("@I", index))
    sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_IF, index)
    sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_LOOP, 1)
    sock.setsockopt(socket.IPPROTO_IPV6, _IPV6_MULTICAST_ALL, 0)


def _ipv4_address(sock: socket.socket, name: str) -> bytes:
    """The interface's IPv4 address (SIOCGIFADDR), so IP_MULTICAST_IF reads back as it; 0.0.0.0 if it has none."""
    try:
        ifreq = fcntl.ioctl(sock.fileno(), _SIOCGIFADDR, struct.pack("256s", name.encode()[:15]))
    except OSError:
        return bytes(4)  # the interface by its index alone
    return ifreq[20:24]  # struct ifreq: 16-byte name, then sockaddr_in (family, port, address)


def _interface_flags(name: str) -> int:
    try:
        return int(Path(f"/sys/class/net/{name}/flags").read_text(encoding="ascii"), 16)
    except (OSError, ValueError):
        return 0


class LockstepVirtualBus(VirtualBus):
    """python-can's VirtualBus, handing receivers a light copy that shares the payload, or the frame itself.

    VirtualBus deep-copies every frame for every receiver (≈5.5 µs of its ≈7 µs send), which was
    40 % of a lock-step control period with the emulator in process. Senders here never touch a
    frame after sending it, so each receiver gets its own Message (own timestamp, channel and
    direction) around the same payload; on a channel of just the two ends of a lock-step pair
    (:func:`open_in_process_pair`) the receiver gets the sender's Message itself, stamp and direction
    as the sender left them (the bench marks what it receives as received; the emulator does not look).
    Its receive queue is a SimpleQueue and ``recv`` skips the generic bookkeeping when no filters are
    set. Same channel registry: plain VirtualBus peers interoperate (they put into and take from the
    same kind of queues).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # a C-implemented queue with the same put/get signature: plain VirtualBus peers still put into it
        fast: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        with virtual.channels_lock:
            self.channel[self.channel.index(self.queue)] = fast  # type: ignore[call-overload]
        self.queue = fast  # type: ignore[assignment]

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """As BusABC.recv; without filters, straight from the queue (the lock-step link polls a lot)."""
        if self._filters is not None or self._is_shutdown:  # a shut-down bus raises, as VirtualBus does
            return super().recv(timeout)
        try:
            return self.queue.get_nowait() if not timeout else self.queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._is_shutdown:
            self._check_if_open()  # raises
        peers: list[Any] = self.channel  # plain VirtualBus peers' queue.Queue, lock-step ends' SimpleQueue
        if len(peers) == 2 and self.preserve_timestamps and not self.receive_own_messages:
            peer = peers[1] if peers[0] is self.queue else peers[0]
            if type(peer) is queue.SimpleQueue:  # the other end of a lock-step pair: the frame itself
                peer.put(msg)
                return
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        for bus_queue in peers:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            # the fields set one by one, not through Message.__init__'s keywords (half the cost of a send)
            copy = _new_message(_MESSAGE)
            copy.timestamp = timestamp
            copy.arbitration_id = msg.arbitration_id
            copy.is_extended_id = msg.is_extended_id
            copy.is_remote_frame = msg.is_remote_frame
            copy.is_error_frame = msg.is_error_frame
            copy.channel = self.channel_id
            copy.dlc = msg.dlc
            data = msg.data
            copy.data = data if type(data) is bytearray and not msg.is_remote_frame else _payload(msg)
            copy.is_fd = msg.is_fd
            copy.is_rx = bus_queue is not self.queue
            copy.bitrate_switch = msg.bitrate_switch
            copy.error_state_indicator = msg.error_state_indicator
            try:
                bus_queue.put(copy, block=True, timeout=timeout)
            except Exception as error:  # queue.Full
                raise can.CanOperationError(
                    "could not send to every receiver on the virtual channel"
                ) from error


_MESSAGE = can.Message
_new_message = object.__new__  # a Message with no field set yet: LockstepVirtualBus.send sets every one


def data_frame(
    arbitration_id: int,
    data: bytes | bytearray,
    timestamp: float = 0.0,
    is_rx: bool = True,
    dlc: int | None = None,
) -> can.Message:
    """A standard data frame, as ``can.Message(arbitration_id=..., is_extended_id=False, data=...)`` makes
    it (``data`` kept if a bytearray, else copied into one), its fields set one by one: less than half the
    cost of the constructor's keywords, and every period builds several."""
    msg = _new_message(_MESSAGE)
    msg.timestamp = timestamp
    msg.arbitration_id = arbitration_id
    msg.is_extended_id = False
    msg.is_remote_frame = False
    msg.is_error_frame = False
    msg.channel = None
    msg.data = data if type(data) is bytearray else bytearray(data)
    msg.dlc = len(msg.data) if dlc is None else dlc
    msg.is_fd = False
    msg.is_rx = is_rx
    msg.bitrate_switch = False
    msg.error_state_indicator = False
    return msg


def _payload(msg: can.Message) -> bytearray:
    """The payload as Message.__init__ keeps it: empty for a remote frame or none, else a bytearray."""
    return bytearray() if msg.data is None or msg.is_remote_frame else bytearray(msg.data)


def open_in_process_pair(channel: str) -> tuple[can.BusABC, can.BusABC]:
    """Two ends of a private in-process bus with sender time stamps (the lock-step link)."""
    logger.debug("in-process bus pair %s opened (lock-step)", channel)
    return (
        LockstepVirtualBus(channel=channel, preserve_timestamps=True),
        LockstepVirtualBus(channel=channel, preserve_timestamps=True),
    )


def frame_bits(msg: can.Message) -> int:
    """Bits a classic CAN data frame occupies on the wire, interframe space included, without stuff bits.

    Standard frame: 47 + 8·DLC bits; extended: 67 + 8·DLC (ISO 11898-1 field lengths). Bit stuffing
    adds up to ≈20 % more, data-dependent, so loads computed from this are a lower bound (as
    ``canbusload`` without ``-b``).
    """
    return (67 if msg.is_extended_id else 47) + 8 * len(msg.data)


@dataclass(slots=True)
class BusLoad:
    """Every frame on the bus, sent and received, each once: for a bus-load figure over some span of time.

    ``first_s``/``last_s`` are the earliest and latest frame time stamps: in lock-step they are bus
    (simulated) time, the only honest denominator there (the wall clock only says how fast this host ran).
    """

    frames: int = 0
    bits: int = 0
    first_s: float | None = None
    last_s: float | None = None

    def add(self, msg: can.Message) -> None:
        self.frames += 1
        self.bits += frame_bits(msg)
        stamp = msg.timestamp
        last = self.last_s
        if last is None:
            self.first_s = self.last_s = stamp
        elif stamp > last:
            self.last_s = stamp

    @property
    def span_s(self) -> float:
        """Bus time from the first frame to the last (0 without frames)."""
        return (self.last_s - self.first_s) if self.first_s is not None and self.last_s is not None else 0.0

    def as_dict(self, span_s: float, bitrate: int, time_basis: str) -> dict[str, float | int | str | None]:
        """Frames and bits, and their share of ``bitrate`` over ``span_s`` of ``time_basis`` (None for an empty span)."""
        rate = self.bits / span_s if span_s > 0 else None
        return {
            "frames": self.frames,
            "bits": self.bits,
            "span_s": span_s,
            "time_basis": time_basis,
            "frames_per_s": self.frames / span_s if span_s > 0 else None,
            "load_pct": 100.0 * rate / bitrate if rate is not None else None,
        }
