base: realistic
description: friction x0.5 (warm oil, run-in seals)
friction_scale: 0.5
