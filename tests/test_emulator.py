"""The emulated rig on a bus: CiA-402 drive, configured supervision, NMT, bad frames, the emulator service port."""

from __future__ import annotations

import math
from pathlib import Path

import can
import canopen
import numpy as np
import pytest
from canopen.sdo import SdoAbortedError

from drivers import cia402
from drivers.canopen_link import canopen_link
from drivers.channel import NMT_RESET_NODE
from drivers.cia402 import Command, Goal, State
from drivers.devices import EDS_DIR, Supervision
from drivers.protocol import DBC_PATH, Codec
from plant_emulator.canopen_devices import EMCY_HEARTBEAT, EMCY_RPDO_TIMEOUT, OPERATIONAL
from plant_emulator.device_models import Noise
from plant_emulator.emulator import Emulator, emulator_version
from tests.conftest import InProcessRig
from tests.helpers import DriverSide


@pytest.fixture
def side(rig: InProcessRig, codec: Codec) -> DriverSide:
    driver_side = DriverSide(codec, rig.bus, rig.emulator.pump)
    driver_side.start_nodes()
    driver_side.tick()
    return driver_side


def test_no_pdos_before_nmt_start(rig: InProcessRig, codec: Codec) -> None:
    side = DriverSide(codec, rig.bus, rig.emulator.pump)
    for _ in range(5):
        side.tick(send_command=False)
    assert side.inbox.latest("ENCODER_TPDO1") is None
    boot_up = side.inbox.latest("HEARTBEAT_1")  # the boot-up message came, and nothing after it:
    assert boot_up is not None and boot_up.values["NmtState"] == 0  # 0x1017 = 0 at power-up, as a real drive
    side.start_nodes()
    side.tick()
    assert side.inbox.latest("ENCODER_TPDO1") is not None


def test_cia402_enable_sequence_and_velocity_mode(side: DriverSide, rig: InProcessRig) -> None:
    seen = []
    side.drive.goal = Goal.ENABLED
    for _ in range(10):
        side.tick()
        seen.append(side.drive.state(side.now))
    assert [s for i, s in enumerate(seen) if i == 0 or s is not seen[i - 1]][:4] == [
        State.SWITCH_ON_DISABLED,
        State.READY_TO_SWITCH_ON,
        State.SWITCHED_ON,
        State.OPERATION_ENABLED,
    ]
    angle0 = side.sensors.encoder(side.now).angle_deg
    for _ in range(500):
        side.tick(velocity_rpm=1000.0)
    status = side.drive.status(side.now)
    assert status.velocity_rpm == pytest.approx(1000.0, abs=1.0)
    assert status.mode == cia402.MODE_CSV
    rudder_rate = (side.sensors.encoder(side.now).angle_deg - angle0) / 0.5
    expected = math.degrees(rig.emulator.plant.params.ratio * 1000 * 2 * math.pi / 60)
    assert rudder_rate == pytest.approx(expected, rel=0.1)
    assert side.sensors.power(side.now).power_w > 100


def test_torque_mode(rig: InProcessRig, codec: Codec) -> None:
    side = DriverSide(codec, rig.bus, rig.emulator.pump)
    side.start_nodes(mode="cst")  # commissioning writes 0x6060 = 10 and waits for 0x6061
    side.tick()
    side.enable()
    for _ in range(50):
        side.tick(torque_nm=3.0)
    status = side.drive.status(side.now)
    assert status.mode == cia402.MODE_CST
    assert status.torque_nm == pytest.approx(3.0, abs=0.01)


def _emcy_codes(frames: list[can.Message], node_id: int = 1) -> list[int]:
    return [int.from_bytes(m.data[:2], "little") for m in frames if m.arbitration_id == 0x80 + node_id]


def test_rpdo_timeout_gives_the_configured_reaction(side: DriverSide, rig: InProcessRig) -> None:
    """Supervision is what commissioning wrote (RPDO deadline 10 ms, 0x6007 quick stop), nothing hard-wired."""
    side.enable()
    for _ in range(200):
        side.tick(velocity_rpm=2000.0)
    frames: list[can.Message] = []
    rig.emulator.transmit = lambda msg: (frames.append(msg), rig.peer.send(msg))  # type: ignore[func-returns-value]
    silent = side.ticks_until(
        lambda: side.drive.state(side.now) is not State.OPERATION_ENABLED, 100, send_command=False
    )
    assert 10 <= silent <= 12, "the deadline of 0x1400 sub 5, within one period"
    assert _emcy_codes(frames) == [EMCY_RPDO_TIMEOUT] and rig.emulator.drive.error_code == EMCY_RPDO_TIMEOUT
    assert side.drive.state(side.now) is State.QUICK_STOP_ACTIVE
    side.ticks_until(lambda: side.drive.state(side.now) is State.SWITCH_ON_DISABLED, 300, send_command=False)
    assert abs(side.drive.status(side.now).velocity_rpm) < 10.0, "the motor braked to standstill"


def test_heartbeat_consumer_gives_the_configured_reaction(rig: InProcessRig, codec: Codec) -> None:
    side = DriverSide(codec, rig.bus, rig.emulator.pump)
    sup = Supervision(heartbeat_consumer_ms=50, rpdo_timeout_ms=0, reaction="fault")
    side.commission(supervision=sup)
    side.outbox.send("NMT", {"NmtCommand": 1, "NmtNodeId": 0})
    side.tick()
    side.enable()
    side.outbox.send("HEARTBEAT_BENCH", {"NmtState": 5})  # supervision starts with the first heartbeat
    frames: list[can.Message] = []
    rig.emulator.transmit = lambda msg: (frames.append(msg), rig.peer.send(msg))  # type: ignore[func-returns-value]
    faulted = side.ticks_until(lambda: rig.emulator.drive.state.faulted, 100)
    assert 50 <= faulted <= 52
    assert _emcy_codes(frames) == [EMCY_HEARTBEAT] and rig.emulator.drive.error_code == EMCY_HEARTBEAT
    side.drive.goal = Goal.DISABLED  # no fault reset: watch the reaction end in FAULT
    side.ticks_until(lambda: side.drive.state(side.now) is State.FAULT, 300)


def test_quick_stop_then_disabled_and_fault_reset(side: DriverSide, rig: InProcessRig) -> None:
    side.enable()
    for _ in range(100):
        side.tick(velocity_rpm=1500.0)
    side.drive.goal = Goal.QUICK_STOP
    side.ticks_until(lambda: side.drive.state(side.now) is State.SWITCH_ON_DISABLED, 200)
    assert abs(side.drive.status(side.now).velocity_rpm) < 10.0
    rig.emulator.drive.fault(0x2310, rig.emulator.now())  # sends EMCY 0x2310, 0x603F = 0x2310
    side.tick()
    assert side.drive.state(side.now) is State.FAULT and rig.emulator.drive.error_code == 0x2310
    side.enable()  # fault reset is part of the way up
    assert rig.emulator.drive.error_code == 0


def test_bad_commands_never_reach_the_drive(side: DriverSide, rig: InProcessRig, codec: Codec) -> None:
    side.enable()
    frames: list[can.Message] = []
    rig.emulator.transmit = lambda msg: (frames.append(msg), rig.peer.send(msg))  # type: ignore[func-returns-value]
    good = codec.encode("DRIVE_RPDO1", {"Controlword": 0, "TargetVelocity": 0, "TargetTorque": 0})
    short = can.Message(arbitration_id=good.arbitration_id, data=bytes(good.data[:6]), is_extended_id=False)
    empty = can.Message(arbitration_id=good.arbitration_id, data=b"", is_extended_id=False)
    for msg in (short, empty):
        rig.bus.send(msg)
        rig.emulator.pump()
    side.tick(velocity_rpm=100.0)
    assert side.drive.state(side.now) is State.OPERATION_ENABLED, (
        "a disable-voltage frame of the wrong length was obeyed"
    )
    assert _emcy_codes(frames) == [0x8210], "too short a PDO: EMCY 0x8210 once (CiA 301)"


def test_nmt_reset_reboots_the_drive(side: DriverSide, rig: InProcessRig) -> None:
    side.enable()
    side.outbox.send("NMT", {"NmtCommand": NMT_RESET_NODE, "NmtNodeId": 1})
    rig.emulator.pump()
    assert rig.emulator.drive.state is State.SWITCH_ON_DISABLED
    assert rig.emulator.drive.device.state != OPERATIONAL
    assert rig.emulator.encoder.device.state == OPERATIONAL


def test_emulator_service_port_selects_presets_and_resets(rig: InProcessRig) -> None:
    """The simulator node (126): SDO objects, outside CiA 301's restricted COB-IDs."""
    with canopen_link(rig.bus, pump=rig.emulator.pump) as link:
        node = canopen.RemoteNode(126, str(EDS_DIR / "rudder_simulator.eds"))
        link.network.add_node(node)
        assert (node.sdo[0x2F02].raw, node.sdo[0x2F04].raw, node.sdo[0x2F01].raw) == (
            "sync",
            1000,
            "realistic",
        )
        assert node.sdo[0x2F03].raw == emulator_version()
        node.sdo[0x2F01].raw = "paper"
        node.sdo[0x2F00].raw = 2
        assert rig.emulator.preset.name == "paper" and rig.emulator.plant.time == 0.0
        with pytest.raises(SdoAbortedError) as aborted:
            node.sdo[0x2F01].raw = "no-such-preset"
        assert aborted.value.code == 0x06090030
        assert cia402.decode_statusword(node.sdo[0x2F05].raw) is State.SWITCH_ON_DISABLED


def test_controlword_decoding_table() -> None:
    previous = 0
    assert cia402.decode_controlword(0x06, previous) is Command.SHUTDOWN
    assert cia402.decode_controlword(0x07, previous) is Command.SWITCH_ON
    assert cia402.decode_controlword(0x0F, previous) is Command.ENABLE_OPERATION
    assert cia402.decode_controlword(0x02, previous) is Command.QUICK_STOP
    assert cia402.decode_controlword(0x00, previous) is Command.DISABLE_VOLTAGE
    assert cia402.decode_controlword(0x80, 0x00) is Command.FAULT_RESET
    assert cia402.decode_controlword(0x80, 0x80) is Command.DISABLE_VOLTAGE  # no edge, no reset


SELF_TIMED = (
    State.NOT_READY_TO_SWITCH_ON,
    State.FAULT_REACTION_ACTIVE,
    State.QUICK_STOP_ACTIVE,
)  # the device leaves these


@pytest.mark.parametrize("start", [s for s in State if s not in SELF_TIMED])
def test_next_controlword_reaches_enabled_from_every_state_the_bench_can_act_on(start: State) -> None:
    state, previous, phase = start, 0, False
    for _ in range(8):
        phase = not phase
        word = cia402.next_controlword(state, Goal.ENABLED, phase)
        state = cia402.transition(state, cia402.decode_controlword(word, previous))
        previous = word
    assert state is State.OPERATION_ENABLED
    assert cia402.decode_statusword(state.bits | 0x0210) is state


def test_every_state_round_trips_through_its_statusword() -> None:
    for state in State:
        assert cia402.decode_statusword(state.bits) is state
        assert cia402.decode_statusword(state.bits | 0x0290) is state  # voltage, warning, remote bits set


def test_emulator_lock_step_advance_without_sync(codec: Codec, rig: InProcessRig) -> None:
    emulator: Emulator = rig.emulator
    emulator.advance(0.25)
    assert emulator.plant.time == pytest.approx(0.25)
    assert rig.bus.recv(0) is not None  # heartbeats and boot-up came out on the bus


@pytest.mark.parametrize(("factor", "offset"), [(1, 0), (1, 0.5)])
def test_the_command_as_the_drive_gets_it_is_the_frame_decoded(
    tmp_path: Path, factor: int, offset: float
) -> None:
    """The values sent, when the DBC carries them as plain integers; the frame decoded when a station DBC
    scales or offsets a command signal (a zero speed then reaches the drive as the offset)."""
    text = DBC_PATH.read_text(encoding="utf-8").replace(
        "SG_ TargetVelocity : 16|32@1- (1,0) [-2147483648|2147483647]",
        f"SG_ TargetVelocity : 16|32@1- ({factor},{offset}) [-1073741824|1073741823]",
    )
    dbc = tmp_path / "scaled.dbc"
    dbc.write_text(text, encoding="utf-8")
    codec = Codec(dbc)
    with can.Bus(interface="virtual", channel=f"received-{offset}") as bus:
        side = DriverSide(codec, bus)
        msg = side.drive.command(0.0, velocity_rpm=0.0)
        assert msg is not None
        decoded = codec.decode(msg).values
        received = side.drive.received(msg)
        assert received.keys() == {"Controlword", "TargetVelocity", "TargetTorque"}
        assert {name: decoded[name] for name in received} == received
        assert received["TargetVelocity"] == offset


def test_the_noise_drawn_ahead_is_numpys_draw_by_draw() -> None:
    """The same numbers as ``rng.normal(0.0, scale)`` call by call, past the end of a block, whatever the scales
    (two transmitters share one stream: p1 then p2)."""
    noise, rng = Noise(np.random.default_rng(7)), np.random.default_rng(7)
    scales = [0.3, 0.01, 5.0, 1e-3] * (Noise.BLOCK // 2)
    assert [noise.normal(scale) for scale in scales] == [float(rng.normal(0.0, scale)) for scale in scales]
