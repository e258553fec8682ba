# The start of the paper twin's fit (plant_emulator/presets/paper.yaml says the command). A first stage from the
# earlier look-alike (soft oil 6 L, Tc 3 kN·m, LuGre as plant_emulator/MODEL.md §7) with the soft start off (it capped every peak at
# 2-5 kW; 16 kW needs full torque at ≥ 290 rad/s), kp_speed 2, βe 90 MPa, Ts± 5/6 kN·m, T_L −2.5 kN·m ended at
# βe 53 MPa, Ts± 3.57/5.27 kN·m, T_L −4.9 kN·m, kp_speed 0.91, PID kp 9.05: a load bias above Ts+, an overhauling
# gear that `bench identify` cannot identify (tc < 0). This start is that end point with the bias inside Ts+, and the
# fit's bounds keep it there (T_L ≥ −3 kN·m, Ts+ ≥ 3.6 kN·m).
base: realistic
plant: {beta_e: 5.33e+7, v0: 3.0e-3, accel_limit: 0.0, kp_speed: 0.908, tc: 3000.0, ts_pos: 4500.0, ts_neg: 5270.0,
        ws: 0.02, sigma0: 1.5e+7, sigma1: 2.74e+4, sigma2: 1500.0}
load_torque: -3000.0
step_s: 5.0e-5
