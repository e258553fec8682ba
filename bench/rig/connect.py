"""Composition root: turns a station file into a live connection (bus, codec, emulator or not).

The only place in the bench that knows the plant emulator exists: ``emulator: in_process`` builds
one on a private in-process bus and pumps it lock-step; ``external`` talks to a ``plant-emulator``
process over the station's bus (presets selected by SDO on its simulator node); ``none`` is the real rig.
"""

from __future__ import annotations

import itertools
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import can

from bench.config import StationConfig
from bench.errors import BenchError
from bench.rig.clock import RealtimeClock, SimClock
from bench.rig.echo_clock import EchoClock
from dbc import dbc_path
from drivers.devices import LOADER_NODE
from drivers.protocol import Codec
from drivers.sync import SyncProducer, choose_producer
from drivers.transport import open_bus, open_in_process_pair
from plant_emulator.emulator import Emulator
from plant_emulator.params import Preset

_channel_numbers = itertools.count(1)
logger = logging.getLogger(__name__)


@dataclass
class Connection:
    station: StationConfig
    codec: Codec
    bus: can.BusABC
    emulator: Emulator | None = None
    _peer_bus: can.BusABC | None = None

    @property
    def in_process(self) -> bool:
        return self.emulator is not None

    def close(self) -> None:
        self.bus.shutdown()
        if self._peer_bus is not None:
            self._peer_bus.shutdown()
        logger.info("station %s: bus closed", self.station.name)


def make_codec(station: StationConfig) -> Codec:
    """The station's codec: its DBC files (key ``dbc``, merged), its node IDs, its nodes, and everything the bench
    itself needs (what its sensors read is checked by the station's bindings, :mod:`drivers.bindings`).

    :raises ProtocolError: a DBC cannot be loaded, two share a message, or one lacks a required message or signal.
    """
    paths, node_ids, absent = codec_inputs(station)
    return Codec(list(paths), node_ids=node_ids, absent_nodes=absent)


def codec_inputs(station: StationConfig) -> tuple[tuple[Path, ...], dict[str, int], tuple[str, ...]]:
    """What :func:`make_codec` makes the station's codec from: its DBC files, node IDs and the nodes absent
    from its bus (the optional load simulator's frames are not on it without one); equal inputs, equal codec."""
    absent = () if station.loader is not None else (LOADER_NODE,)
    return tuple(dbc_path(name) for name in station.dbc_files), station.node_ids(), absent


def connect(station: StationConfig, codec: Codec, preset: Preset | None = None) -> Connection:
    """Open the station's bus; with ``emulator: in_process`` also build the emulator for ``preset``.

    :raises TransportError: the bus cannot be opened.
    """
    if station.emulator == "in_process":
        if preset is None:
            raise ValueError("an in-process emulator needs a preset")
        # a private channel per connection: parallel runs and tests never share a virtual bus
        channel = f"{station.bus.channel}-{os.getpid()}-{next(_channel_numbers)}"
        bus, peer_bus = open_in_process_pair(channel)
        try:
            emulator = Emulator(
                peer_bus,
                preset,
                clock="sync",
                sync_period_s=station.period_s,
                codec=codec,
                devices=station.devices,
                base_dir=station.base_dir,
                simulator_node_id=station.emulator_node_id,
            )
            emulator.start()
            logger.info(
                "station %s: in-process emulator (preset %s, lock-step) on a private bus %s",
                station.name,
                preset.name,
                channel,
            )
        except BaseException:  # a device it cannot serve (named): no bus left open behind that one line
            bus.shutdown()
            peer_bus.shutdown()
            raise
        return Connection(station, codec, bus, emulator, peer_bus)
    return Connection(station, codec, open_bus(station.bus.to_bus_config()))


def make_clock(station: StationConfig, connection: Connection) -> SimClock | RealtimeClock | EchoClock:
    """The station's period clock on this connection: lock-step, the Python real-time clock, or (socketcan in
    real time) the kernel's SYNC echo as tick (a run's loop and ``bench rt-check`` alike)."""
    try:
        producer = choose_producer(station.sync.producer, station.bus.interface, station.clock == "realtime")
    except ValueError as error:
        raise BenchError(f"station {station.name}: {error}") from None
    if station.clock != "realtime":
        return SimClock(station.period_s)
    if producer == "python":
        return RealtimeClock(station.period_s)
    sync = SyncProducer(connection.bus, station.period_s, station.sync.counter_overflow, kernel=True)
    return EchoClock(sync, window_s=station.sync.window_us * 1e-6)
