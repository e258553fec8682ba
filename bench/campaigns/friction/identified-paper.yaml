# identified on emulated, preset paper (bench identify --preset paper)
tc: 2918.993
ts: 5172.5
ws: 0.068291
sigma0: 11018162.1
sigma1: 23471.4
sigma2: 2875.592
load_torque: -2830.0
residual_rms: 169.575
std:
  tc: 810.17551
  sigma2: 4831.451695
  ws_low: 0.000316
  ws_high: 3.162278
  sigma0_spread: 5551448.978667
source: 'bench identify: 4 steady points, breakaway ±; sigma1 = 2·0.5·sqrt(sigma0·J_m), not identified; rejected (stick-slip): v0p5_pos, v0p5_neg, v0p8_pos, v0p8_neg, v1p2_pos, v1p2_neg, v2p0_pos, v2p0_neg,
  v3p0_pos, v3p0_neg, v5p0_pos, v5p0_neg; ws not identifiable (no steady point in the Stribeck region); set to half the slowest steady speed'
