base: realistic
description: sensor noise (encoder 0.005 deg, pressure 0.2 bar, power 50 W)
sensors: {angle_noise_deg: 0.005, pressure_noise_bar: 0.2, power_noise_w: 50.0}
