# A small version of fig4 for CI and a first look (under 2 minutes on 2 cores): three robot
# sizes, the three rugosities, two seeds, both gaits, D = 30 and 60 cm.
name: fig4-quick
n_modules: [3, 5, 8]
rugosity: [0.0, 0.17, 0.32]
seeds: [0, 1]
gaits:
  default: {}
  CM: {vertical_amplitude: 0.3}
distances: [0.3, 0.6]
measure_from: pad_exit   # as fig4
period_cap: 15
distribution: uniform
reference_periods: 4
