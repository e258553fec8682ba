base: realistic
description: load bias +3 kN.m
load_torque: 3000.0
