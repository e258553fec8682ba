base: realistic
description: friction x2 (cold oil)
friction_scale: 2.0
