# An example for the real rig on can0 (adapt node IDs, limits and the nameplate data).
#   sudo ip link set can0 up type can bitrate 1000000 restart-ms 100
name: rig-can0
description: Real steering gear on SocketCAN can0 at 1 Mbit/s, real time at 1 kHz
bus:
  interface: socketcan
  channel: can0
  bitrate: 1000000
nodes:
  drive: 1
  encoder: 2
  pmeter: 3
  press: 4
period_s: 0.001
clock: realtime
emulator: none
trace: asc
safety:
  angle_command_limit_deg: 35.0
  angle_trip_deg: 36.0
  speed_limit_rpm: 3000.0
  torque_limit_nm: 47.6
  stale_periods: 3
  heartbeat_timeout_s: 0.35
  max_overruns: 20
  overrun_window_s: 1.0
gear:
  pump_displacement_m3_rev: 1.0e-5
  vane_displacement_m3_rad: 2.5e-3
  rudder_inertia_kg_m2: 50.0
  motor_inertia_kg_m2: 1.6e-3
