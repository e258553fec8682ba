base: realistic
description: rudder inertia x0.5
plant: {j_m: 25.0}
