# identified on emulated, preset realistic
tc: 1035.447
ts: 1487.5
ws: 0.014594
sigma0: 10163653.0
sigma1: 22542.9
sigma2: 2266.033
load_torque: 0.0
residual_rms: 18.351
std:
  tc: 9.852027
  sigma2: 93.503306
  ws_low: 0.013617
  ws_high: 0.01564
  sigma0_spread: 0.0
source: 'bench identify: 16 steady points, breakaway ±; sigma1 = 2·0.5·sqrt(sigma0·J_m), not identified; rejected (stick-slip): none'
