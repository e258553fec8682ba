base: paper
plant: {accel_limit: 0.0, kp_speed: 2.0, ts_pos: 5000.0, ts_neg: 6000.0, beta_e: 9.0e+7, tc: 3000.0}
load_torque: -2500.0
