"""CAN drivers for the rudder rig: codec, transport, CiA-402 servo drive and the sensors.

The same drivers talk to the real rig and to :mod:`plant_emulator`; only the bus differs.
"""
