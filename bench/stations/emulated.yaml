# The embedded default: the plant emulator in this process on a private in-process bus,
# lock-step with the loop (each SYNC advances the plant by one period). No hardware, no root.
name: emulated
description: Plant emulator in process, lock-step (repeatable bit for bit, faster than real time)
bus:
  interface: virtual
  channel: rudder-bench
period_s: 0.001
clock: sync
emulator: in_process
