# identified on emulated, preset realistic (bench identify --preset realistic)
tc: 1036.576
ts: 1482.5
ws: 0.014594
sigma0: 10419334.4
sigma1: 22824.7
sigma2: 2258.309
load_torque: 0.0
residual_rms: 18.621
std:
  tc: 9.996921
  sigma2: 94.878721
  ws_low: 0.013617
  ws_high: 0.01564
  sigma0_spread: 0.0
source: 'bench identify: 16 steady points, breakaway ±; sigma1 = 2·0.5·sqrt(sigma0·J_m), not identified; rejected (stick-slip): none'
