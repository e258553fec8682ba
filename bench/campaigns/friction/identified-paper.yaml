# identified on emulated, preset paper (bench identify --preset paper)
tc: 2840.417
ts: 6485.0
ws: 0.068291
sigma0: 10929943.4
sigma1: 23377.3
sigma2: 3280.868
load_torque: -2812.5
residual_rms: 185.422
std:
  tc: 885.878617
  sigma2: 5282.890112
  ws_low: 0.000316
  ws_high: 3.162278
  sigma0_spread: 4843542.159344
source: 'bench identify: 4 steady points, breakaway ±; sigma1 = 2·0.5·sqrt(sigma0·J_m), not identified; rejected (stick-slip): v0p5_pos, v0p5_neg, v0p8_pos, v0p8_neg, v1p2_pos, v1p2_neg, v2p0_pos, v2p0_neg,
  v3p0_pos, v3p0_neg, v5p0_pos, v5p0_neg; ws not identifiable (no steady point in the Stribeck region); set to half the slowest steady speed'
