# The fixed contact-modulation amplitude the `feedback` spec compares with: a sweep of the
# fixed A_v (vertical_amplitude, rad) on R_g = 0.32 for N = 6, five terrain seeds. The A_v
# with the best mean speed (body lengths per cycle) is the `CM` gait of the `feedback` spec,
# for every N and seed (docs/experiments.md, "Contact feedback against open loop").
# `matter-transport experiment run feedback-cm --out DIR`; README.md, "Experiments".
name: feedback-cm
n_modules: [6]
rugosity: [0.32]
seeds: [0, 1, 2, 3, 4]
gaits:
  default: {}                      # A_v = 0: the open-loop gait
  Av010: {vertical_amplitude: 0.1}
  Av020: {vertical_amplitude: 0.2}
  Av030: {vertical_amplitude: 0.3}
  Av040: {vertical_amplitude: 0.4}
distances: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.9, 1.2]   # as the feedback spec: 1.2 m ends a trial
measure_from: gait_start   # as the feedback spec
period_cap: 40          # as fig4
distribution: uniform
reference_periods: 6
