# FITTED to the seed paper's PID numbers (bench/campaigns/targets/paper-pid.yaml, Figs. 7-9), in two fits by
#   bench calibrate --targets bench/campaigns/targets/paper-pid.yaml --campaign paper
#     --preset bench/campaigns/targets/paper-start.yaml
#     --fit plant.beta_e,plant.ts_pos,plant.ts_neg,load_torque,plant.kp_speed,controller.pid.kp
#     --bounds=plant.beta_e=3e7:3e8 --bounds=plant.ts_pos=3600:12000 --bounds=plant.ts_neg=3000:15000
#     --bounds=load_torque=-3000:0 --bounds=plant.kp_speed=0.3:4 --bounds=controller.pid.kp=2:20 --jobs 2 --max-evals 8
# and the same again from the first fit's end point once the plant started at rest under its load bias (before, it
# crept 0.05° at the start; plant_emulator/MODEL.md §4). The values below are the second fit's end point, rounded to 3 digits;
# calibrate calls every key "not identifiable" (sd > 50 %; T_L ends at its bound): the residual is dominated by the
# sine's stick-slip span and peak power, which no key in the box produces. Target by target see README
# "Calibration". The fitted PID (kp 11.6) is in bench/campaigns/paper.yaml.
# Oil volume, Tc and the LuGre dynamics are the earlier look-alike's (plant_emulator/MODEL.md §7); the drive's soft
# start is off (it capped every peak at 2-5 kW, the paper's are 7.6-16 kW).
description: >-
  Paper twin, fitted to the seed paper's PID dead zones and peak powers: very soft oil (beta_e 67 MPa, 6 L circuit),
  no drive soft start, speed loop kp 0.75, Ts+/Ts-/Tc = 6.82/6.39/3 kN·m, -3 kN·m load bias.
plant:
  beta_e: 6.72e+7
  v0: 3.0e-3
  accel_limit: 0.0
  kp_speed: 0.751
  tc: 3000.0
  ts_pos: 6820.0
  ts_neg: 6390.0
  ws: 0.02
  sigma0: 1.5e+7
  sigma1: 2.74e+4
  sigma2: 1500.0
load_torque: -3000.0
step_s: 5.0e-5
