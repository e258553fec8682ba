# identified on emulated, preset realistic
tc: 1031.268
ts: 1450.0
ws: 0.01564
sigma0: 10814361.8
sigma1: 23253.3
sigma2: 2295.237
load_torque: 0.0
residual_rms: 21.343
std:
  tc: 11.808272
  sigma2: 110.734631
  ws_low: 0.014261
  ws_high: 0.016761
  sigma0_spread: 0.0
source: 'bench identify: 16 steady points, breakaway ±; sigma1 = 2·0.5·sqrt(sigma0·J_m), not identified; rejected (stick-slip): none'
