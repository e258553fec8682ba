"""Unit scaling (drivers.scaling) and the DBC-derived PDO mappings (drivers.pdo)."""
from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.devices import DeviceConfig, default_devices
from drivers.errors import ProtocolError
from drivers.pdo import pdo_mappings
from drivers.protocol import Codec
from drivers.scaling import (
    EDS_FALLBACK,
    EncoderScaling,
    drive_scaling,
    encoder_scaling,
    pressure_scaling,
    velocity_rpm_per_unit,
)

DEVICES = default_devices()
EDS_ON_MAIN = Path(__file__).parents[1] / "drivers" / "eds"


def test_0x60a9_prefix_and_unit() -> None:
    assert velocity_rpm_per_unit(0x00B44700) == 1.0
    assert velocity_rpm_per_unit(0xFDB44700) == pytest.approx(1e-3)
    assert velocity_rpm_per_unit(0x00B40300) == 60.0
    with pytest.raises(ValueError, match="0x60A9 = 0x00B50300"):
        velocity_rpm_per_unit(0x00B50300)


def test_default_devices_scale_as_their_eds_say() -> None:
    drive = drive_scaling(DEVICES["drive"])
    assert (drive.velocity_rpm_per_unit, drive.rated_torque_nm) == (pytest.approx(1e-3), 23.8)
    assert drive.velocity_units(1500.0) == 1_500_000 and drive.torque_permille(47.6) == 2000
    assert encoder_scaling(DEVICES["encoder"]).counts_per_rev == 2**18
    assert pressure_scaling(DEVICES["press"]).bar("p1", 12345) == pytest.approx(123.45)
    override = DeviceConfig(profile="cia402", dbc_node="DRIVE", node_id=1, eds="generic_cia402", velocity_rpm_per_unit=0.1, rated_torque_nm=10.0)
    assert (drive_scaling(override).velocity_rpm_per_unit, drive_scaling(override).rated_torque_nm) == (0.1, 10.0)
    assert drive_scaling(DEVICES["drive"], read=lambda i, s: {0x60A9: 0x00B44700, 0x6076: 5000, 0x6075: 2000}[i]).rated_torque_nm == 5.0
    with pytest.raises(ValueError, match=re.escape("no object 0x6075.0")):
        drive_scaling(DEVICES["drive"], read=lambda i, s: {0x60A9: 0x00B44700, 0x6076: 5000}[i])


@pytest.mark.skipif(not (EDS_ON_MAIN / "generic_cia402.eds").is_file(), reason="the shipped EDS files are not on this branch yet")
def test_the_fallback_numbers_are_the_eds_defaults() -> None:
    from drivers.scaling import _eds_defaults

    for name, values in EDS_FALLBACK.items():
        defaults = _eds_defaults(str(EDS_ON_MAIN / f"{name}.eds"))
        assert {key: defaults[key] for key in values} == values


@given(st.floats(-179.0, 179.0), st.integers(0, 2**32 - 1), st.sampled_from([-1, 1]), st.sampled_from([2**18, 2**32]))
def test_encoder_angle_round_trips_across_the_wrap(angle: float, zero: int, sign: int, measuring_range: int) -> None:
    scaling = EncoderScaling(2**18, zero % measuring_range, sign, measuring_range)
    position = scaling.position(angle)
    assert 0 <= position < measuring_range
    assert scaling.angle_deg(position) == pytest.approx(angle, abs=360.0 / 2**18)


def test_pdo_mappings_come_from_the_dbc() -> None:
    codec = Codec()
    drive = {m.pdo: m for m in pdo_mappings(codec, "DRIVE", node_id=5)}
    assert drive["RPDO1"].entries == (0x60400010, 0x60FF0020, 0x60710010)
    assert (drive["RPDO1"].cob_id, drive["RPDO1"].communication_index, drive["RPDO1"].mapping_index) == (0x205, 0x1400, 0x1600)
    assert drive["TPDO2"].entries == (0x603F0010, 0x60610008, 0x60780010) and drive["TPDO2"].mapping_index == 0x1A01
    assert [m.entries for m in pdo_mappings(codec, "ENCODER")] == [(0x60040020,)]
    assert [m.entries for m in pdo_mappings(codec, "PRESS")] == [(0x91300120, 0x91300220)]
    assert pdo_mappings(codec, "PMETER") == ()  # lab-built: no object dictionary
    with pytest.raises(ProtocolError, match="no CANopen node"):
        pdo_mappings(codec, "GYRO")


def test_a_pdo_with_a_gap_is_refused(tmp_path: Path) -> None:
    from dbc import DBC_PATH

    text = DBC_PATH.read_text().replace(" SG_ TorqueActual : 48|16@1-", " SG_ TorqueActual : 50|14@1-").replace(
        "[-32768|32767] \"permille\" BENCH\n\nBO_ 641", "[-8192|8191] \"permille\" BENCH\n\nBO_ 641")
    path = tmp_path / "gap.dbc"
    path.write_text(text)
    with pytest.raises(ProtocolError, match="TorqueActual: starts at bit 50"):
        pdo_mappings(Codec(path), "DRIVE")
