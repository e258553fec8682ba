# identified on emulated, preset paper, runs in runs/20261221-183220-identify-paper
tc: 3426.812
ts: 1351.25
ws: 0.068291
sigma0: 9403685.2
sigma1: 21683.7
sigma2: 0.0
load_torque: -88.75
residual_rms: 2910.071
std:
  tc: 1694.738062
  ws_low: 0.000316
  ws_high: 3.162278
  sigma0_spread: 3357796.462215
source: 'bench identify: 4 steady points, breakaway ±; sigma1 = 2·0.5·sqrt(sigma0·J_m), not identified; rejected (stick-slip): v0p5_pos, v0p5_neg, v0p8_pos, v0p8_neg, v1p2_pos, v1p2_neg, v2p0_pos, v2p0_neg,
  v3p0_pos, v3p0_neg, v5p0_pos, v5p0_neg; ws not identifiable (no steady point in the Stribeck region); set to half the slowest steady speed; viscous term not identifiable (fit gave a negative value); set
  to 0'
