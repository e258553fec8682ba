# Deliberately wrong: half the identified Coulomb and breakaway torques of the realistic gear, no
# Stribeck knowledge. Start ibac from this to watch adaptation (ibac_theta_f in signals.csv) at work.
tc: 500.0
ts: 750.0
ws: 0.05
sigma0: 1.0e+7
sigma1: 2.2e+4
sigma2: 1000.0
load_torque: 0.0
source: hand-written, wrong on purpose
