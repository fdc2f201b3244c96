# Fig. 4 of Chong et al. (Science 2023): transport time T_[D = 60 cm] of robots of N = 3..8
# leg pairs on block terrain of rugosity R_g = 0, 0.17 and 0.32, 10 terrain seeds each,
# with the default open-loop gait and the contact-modulation (CM) gait.
# `matter-transport experiment run fig4 --out DIR`; README.md, "Experiments".
name: fig4
n_modules: [3, 4, 5, 6, 7, 8]
rugosity: [0.0, 0.17, 0.32]
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
gaits:
  default: {}
  CM: {vertical_amplitude: 0.3}   # the vertical body wave of the CM gait (docs/sim.md)
distances: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]   # 60 cm for Fig. 4E; all of them for Fig. 4C
measure_from: pad_exit   # D and the period cap count from the start line past the flat start pad
period_cap: 40          # the capability protocol of docs/sim.md ("Crossing the paper's terrain")
distribution: uniform
reference_periods: 6
