# The paper's tests (plant_emulator/MODEL.md §5): +5° and -5° steps at 0.2 s, and a 5° sine of period 5 s
# over 10 s, on the realistic and the paper-look-alike presets.
name: paper
description: Seed paper Figs. 7-9 - step, negative step and sine; PID against friction compensation and ADRC
presets: [realistic, paper]
tests:
  - name: step_pos
    reference: {type: step, amplitude_deg: 5.0, at_s: 0.2}
    duration_s: 1.5
  - name: step_neg
    reference: {type: step, amplitude_deg: -5.0, at_s: 0.2}
    duration_s: 1.5
  - name: sine
    reference: {type: sine, amplitude_deg: 5.0, frequency_hz: 0.2}
    duration_s: 10.0
controllers:
  - name: pid                      # the baseline: no friction compensation (the paper's Fig. 6A)
    type: pid
    params: {kp: 11.0, ki: 4.0, kd: 0.0}   # fitted with the paper preset (its header comment)
  - name: ibac                     # integral back-stepping adaptive, speed output (the rig's CSV mode)
    type: ibac
    params: {form: speed, friction: "friction/identified-{preset}.yaml"}
  - name: ibac_torque              # the same design with torque output (CST mode, rigid model)
    type: ibac
    params: {form: torque, friction: "friction/identified-{preset}.yaml", sign_width_rad_s: 0.017}
  - name: lugre_ff                 # the LuGre compensation with adaptation off (the ablation)
    type: lugre_ff
    params: {friction: "friction/identified-{preset}.yaml", sign_width_rad_s: 0.017,
             breakaway_speed_rad_s: 0.05}   # the stiction feedforward (plant_emulator/MODEL.md §6.4 rule 14)
  - name: adrc                     # model-free: extended state observer, no friction model
    type: adrc
    params: {omega_c: 10.0, omega_o: 40.0}
# What a controls engineer would sign off, for the compensators; the PID is the baseline they are
# compared with (fitted to the paper's PID), judged by none. Chatter: twice the PID's on the paper gear
# (0.7 kW on a step, 0.25 kW on the sine; metric power_chatter_w); overshoot 10 %; a step settled (±2 %)
# before the test ends on `realistic` (on the `paper` twin one re-breakaway moves the rudder 0.5-0.9°, five to
# nine times the ±0.1° band, and the PID hunts through it: plant_emulator/MODEL.md §4); the sine tracked
# within 1° (as in the robustness sweep).
limits:
  - {metric: power_chatter_w, max: 1400.0, tests: [step_pos, step_neg],
     controllers: [ibac, ibac_torque, lugre_ff, adrc]}
  - {metric: power_chatter_w, max: 500.0, tests: [sine], controllers: [ibac, ibac_torque, lugre_ff, adrc]}
  - {metric: overshoot_pct, max: 10.0, tests: [step_pos, step_neg],
     controllers: [ibac, ibac_torque, lugre_ff, adrc]}
  - {metric: settling_time_s, max: 1.3, tests: [step_pos, step_neg], presets: [realistic],
     controllers: [ibac, ibac_torque, lugre_ff, adrc]}
  - {metric: max_error_deg, max: 1.0, tests: [sine], controllers: [ibac, ibac_torque, lugre_ff, adrc]}
