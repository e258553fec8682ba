# A few seconds of simulated time: a small step and a short sine with the PID baseline.
name: quick
description: Smoke test of the whole chain (seconds)
presets: [realistic]
tests:
  - name: step_pos
    reference: {type: step, amplitude_deg: 2.0, at_s: 0.1}
    duration_s: 1.0
  - name: sine
    reference: {type: sine, amplitude_deg: 2.0, frequency_hz: 0.5}
    duration_s: 2.0
controllers:
  - name: pid
    type: pid
    params: {kp: 8.0, ki: 4.0}
limits:
  - {metric: max_error_deg, max: 2.5}
  - {metric: overshoot_pct, max: 20.0, tests: [step_pos]}
