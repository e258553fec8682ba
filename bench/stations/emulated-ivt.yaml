# The embedded emulator with a non-CANopen shunt power meter (IVT-S style, dbc/ivt_s_example.dbc) instead of the
# lab-built one: big-endian signals, its own 4-bit alive counter, no NMT, no heartbeat, no SDO. It sends from
# power-up and is supervised by staleness (and its counter) only. Its units are the meter's (mA, mV, W, Wh):
# the bindings scale them into the bench's (A, V, W, J). Lock-step, no hardware.
name: emulated-ivt
description: Plant emulator in process, lock-step; DC power from an IVT-S style meter (no CANopen)
bus:
  interface: virtual
  channel: rudder-bench
dbc: [rudder_bench.dbc, ivt_s_example.dbc]
period_s: 0.001
clock: sync
emulator: in_process
devices:
  drive: {profile: cia402, dbc_node: DRIVE, node_id: 1, eds: generic_cia402, expect: {device_type: 0x00020192}}
  encoder: {profile: cia406, dbc_node: ENCODER, node_id: 2, eds: generic_cia406, expect: {device_type: 0x00010196}}
  press: {profile: cia404, dbc_node: PRESS, node_id: 4, eds: generic_cia404, expect: {device_type: 0x00020194}}
  ivt:
    profile: dbc
    dbc_node: IVT           # no node_id: it has none
    signals:
      power_w: IVT_POWER.Power
      voltage_v: {signal: IVT_VOLTAGE.Voltage, factor: 0.001}   # mV -> V
      current_a: {signal: IVT_CURRENT.Current, factor: 0.001}   # mA -> A
      energy_j: {signal: IVT_ENERGY.Energy, factor: 3600.0}     # Wh -> J
