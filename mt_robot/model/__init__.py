"""The matter-transport model of Chong et al., Science 2023: Monte Carlo, bounds, Figure 3.

Pure numpy/scipy/matplotlib (no rclpy). See docs/model.md for the model and its symbols.

* :mod:`~mt_robot.model.profiles`: thrust profiles f (default :class:`RaisedParabola`).
* :mod:`~mt_robot.model.calibration`: :func:`load_calibration` (the simulator's YAML) and
  :func:`load_thrust_csv`.
* :mod:`~mt_robot.model.transport`: :class:`TransportModel` and the vectorized, seeded Monte
  Carlo of eqs. 1 and 2 (:func:`simulate`, :func:`simulate_bacs`).
* :mod:`~mt_robot.model.quantities`: theory mean, D-hat intervals, p0(N), N_{eps,p0}, the
  bound and :func:`plan`.
* :mod:`~mt_robot.model.figures`: Figure 3E-H (:func:`write_fig3`).
* :mod:`~mt_robot.model.limits`: the size limits of a run (inputs are checked with the
  rules of :mod:`mt_robot.common.checks`).
* :mod:`~mt_robot.model.cli` and :mod:`~mt_robot.model.bench`: ``matter-transport model`` and
  ``matter-transport bench model``.
"""
from mt_robot.model.calibration import ProfileFileError, load_calibration, load_thrust_csv
from mt_robot.model.profiles import RaisedParabola, TabulatedProfile
from mt_robot.model.quantities import (bound_premise, displacement_intervals, legs_bound,
                                      minimal_legs, plan, success_probabilities,
                                      theory_mean_speed)
from mt_robot.model.transport import TransportModel, simulate, simulate_bacs

__all__ = ["ProfileFileError", "RaisedParabola", "TabulatedProfile", "TransportModel",
           "bound_premise", "displacement_intervals", "legs_bound", "load_calibration",
           "load_thrust_csv", "minimal_legs", "plan", "simulate", "simulate_bacs",
           "success_probabilities", "theory_mean_speed"]
