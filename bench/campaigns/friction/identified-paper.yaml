# identified on emulated, preset paper (bench identify --preset paper)
tc: 2998.64
ts: 6118.75
ws: 0.068291
sigma0: 11258176.6
sigma1: 23725.7
sigma2: 2340.231
load_torque: -2441.25
residual_rms: 556.839
std:
  tc: 2660.410526
  sigma2: 15865.272146
  ws_low: 0.000316
  ws_high: 3.162278
  sigma0_spread: 5161974.759685
source: 'bench identify: 4 steady points, breakaway ±; sigma1 = 2·0.5·sqrt(sigma0·J_m), not identified; rejected (stick-slip): v0p5_pos, v0p5_neg, v0p8_pos, v0p8_neg, v1p2_pos, v1p2_neg, v2p0_pos, v2p0_neg,
  v3p0_pos, v3p0_neg, v5p0_pos, v5p0_neg; ws not identifiable (no steady point in the Stribeck region); set to half the slowest steady speed'
