# The embedded emulator with the chamber pressures from two single-channel CiA-404 transmitters instead of one
# two-channel device: p1 from `press` (node 4, its input 1), p2 from `press_b` (node 6, its input 1; node 5 is
# kept for the load simulator). The second transmitter's messages (PRESS_B_TPDO1 0x186, EMCY 0x86, heartbeat
# 0x706) are in dbc/second_transmitter.dbc, merged with the bench's own DBC. Lock-step, no hardware.
name: emulated-two-transmitters
description: Plant emulator in process, lock-step; p1 and p2 from two single-channel CiA-404 transmitters
bus:
  interface: virtual
  channel: rudder-bench
dbc: [rudder_bench.dbc, second_transmitter.dbc]
period_s: 0.001
clock: sync
emulator: in_process
devices:
  drive: {profile: cia402, dbc_node: DRIVE, node_id: 1, eds: generic_cia402, expect: {device_type: 0x00020192}}
  encoder: {profile: cia406, dbc_node: ENCODER, node_id: 2, eds: generic_cia406, expect: {device_type: 0x00010196}}
  pmeter: {profile: dbc, dbc_node: PMETER, node_id: 3}
  press:
    profile: cia404
    dbc_node: PRESS
    node_id: 4
    eds: generic_cia404
    expect: {device_type: 0x00020194}
    channels: {p1: 1}      # p1_bar = its analog input 1 (0x9130 sub 1, PRESS_TPDO1.Pressure1)
  press_b:
    profile: cia404
    dbc_node: PRESS_B
    node_id: 6
    eds: generic_cia404
    expect: {device_type: 0x00020194}
    channels: {p2: 1}      # p2_bar = its analog input 1 (PRESS_B_TPDO1.Pressure)
