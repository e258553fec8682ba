# identified on emulated, preset paper
tc: 3047.694
ts: 2982.5
ws: 0.042502
sigma0: 11543190.9
sigma1: 24024.1
sigma2: 2154.881
load_torque: -577.5
residual_rms: 922.526
std:
  tc: 1605.856157
  sigma2: 11051.685618
  ws_low: 0.000316
  ws_high: 3.162278
  sigma0_spread: 4529603.243694
source: 'bench identify: 6 steady points, breakaway ±; sigma1 = 2·0.5·sqrt(sigma0·J_m), not identified; rejected (stick-slip): v0p5_pos, v0p5_neg, v0p8_pos, v0p8_neg, v1p2_pos, v1p2_neg, v2p0_pos, v2p0_neg,
  v3p0_pos, v3p0_neg; ws not identifiable (no steady point in the Stribeck region); set to half the slowest steady speed'
