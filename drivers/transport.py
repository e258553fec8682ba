"""Opens python-can buses from explicit configuration: the only place that constructs a bus.

Never reads ``~/.canrc``, ``can.ini`` or ``CAN_*`` variables: what the station file says is what runs.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import can

from drivers.errors import TransportError

#: Interfaces whose ``bitrate`` belongs to the bus, not to our host (they are software buses).
_NO_BITRATE = frozenset({"virtual", "udp_multicast", "socketcan"})


@dataclass(frozen=True, slots=True)
class BusConfig:
    """Which python-can interface and channel to open, and backend options passed through verbatim."""

    interface: str = "virtual"
    channel: str = "rudder-bench"
    bitrate: int = 1_000_000
    options: Mapping[str, Any] = field(default_factory=dict)

    def describe(self) -> str:
        extra = "".join(f" {k}={v}" for k, v in sorted(self.options.items()))
        return f"{self.interface}:{self.channel}{extra}"


def open_bus(config: BusConfig, **overrides: Any) -> can.BusABC:
    """Open the bus ``config`` names; ``overrides`` (e.g. ``preserve_timestamps``) win over options.

    :raises TransportError: with a one-line reason when the interface or channel cannot be opened.
    """
    kwargs: dict[str, Any] = dict(config.options)
    kwargs.update(overrides)
    if config.interface not in _NO_BITRATE:
        kwargs.setdefault("bitrate", config.bitrate)
    if config.interface == "udp_multicast":
        kwargs.pop("receive_own_messages", None)  # not supported; it receives its own frames anyway
    try:
        return can.Bus(interface=config.interface, channel=config.channel, ignore_config=True, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as error:
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise TransportError(f"cannot open CAN bus {config.describe()}: {reason}") from error
