# Contact feedback against open loop (issue 12; He et al., IEEE T-RO 2025): the open-loop
# gait, the contact-modulation gait at the fixed A_v the `feedback-cm` sweep found best
# (R_g = 0.32, N = 6, 5 seeds: 0.3 rad, docs/experiments.md), and gait_node's contact
# feedback with its default settings (README.md, "Contact feedback"), for N = 3..8 on
# R_g = 0.17 and 0.32, 10 terrain seeds each. Nothing is set per N or per trial.
# `matter-transport experiment run feedback --out DIR`; README.md, "Experiments".
name: feedback
n_modules: [3, 4, 5, 6, 7, 8]
rugosity: [0.17, 0.32]
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
gaits:
  default: {}                          # open loop, A_v = 0
  CM: {vertical_amplitude: 0.3}        # fixed CM: the best fixed A_v of feedback-cm
  feedback: {feedback: true}           # A_v from the measured contacts, from 0
# T_[D = 60 cm] for Fig. 4E; a trial runs on to 1.2 m so that the speed is measured mostly
# after the controller has settled (it needs about 3 periods to move A_v by 0.3 rad)
distances: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.9, 1.2]
measure_from: gait_start   # as the runs of docs/experiments.md, "Contact feedback against open loop"
period_cap: 40          # as fig4
distribution: uniform
reference_periods: 6
