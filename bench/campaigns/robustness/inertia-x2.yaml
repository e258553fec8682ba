base: realistic
description: rudder inertia x2
plant: {j_m: 100.0}
