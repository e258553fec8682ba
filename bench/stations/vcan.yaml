# The emulator in another process over SocketCAN on vcan0, exactly the rig's path.
#   sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0
#   plant-emulator --interface socketcan --channel vcan0 --clock sync
name: vcan
description: External plant-emulator on SocketCAN vcan0, lock-step on SYNC
bus:
  interface: socketcan
  channel: vcan0
period_s: 0.001
clock: sync
emulator: external
