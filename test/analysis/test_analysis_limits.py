"""Joints past their URDF limits, from robot_description and joint_states."""
import numpy as np
import pytest

from mt_robot.analysis.limits import TOLERANCE, joint_limits, limit_excursions
from mt_robot.analysis.output import summary, summary_text
from mt_robot.analysis.report import analyze
from mt_robot.analysis.run import JointSeries, RunData
from mt_robot.contract.description import load_robot

URDF = """<robot name="r">
  <link name="a"/><link name="b"/><link name="c"/><link name="d"/>
  <joint name="hinge" type="revolute"><parent link="a"/><child link="b"/>
    <limit lower="0" upper="0.6" effort="10" velocity="20"/></joint>
  <joint name="slide" type="prismatic"><parent link="b"/><child link="c"/>
    <limit lower="-0.1" upper="0.1" effort="1" velocity="1"/></joint>
  <joint name="wheel" type="continuous"><parent link="c"/><child link="d"/></joint>
</robot>"""


def series(names, positions):
    positions = np.array(positions, dtype=float)
    stamps = np.arange(len(positions), dtype=np.int64) * 10_000_000
    return JointSeries(stamps, tuple(names), positions, np.full(positions.shape, np.nan),
                       stamps)


def test_the_limits_are_those_of_the_revolute_and_prismatic_joints():
    assert joint_limits(URDF) == (("hinge", 0.0, 0.6), ("slide", -0.1, 0.1))


def test_the_stack_robot_limits_its_knees_and_lifts():
    robot = load_robot(3)
    limits = {name: (lower, upper) for name, lower, upper in joint_limits(robot.to_urdf())}
    assert limits[robot.knee_joint_names[0]] == (0.0, robot.leg.compliance_upper)
    assert set(robot.knee_joint_names) <= set(limits)
    assert set(robot.lift_joint_names) <= set(limits)


def test_excursions_past_either_limit_and_their_share_of_the_samples():
    states = series(("wheel", "hinge", "slide"), [
        [9.0, 0.3, 0.0],      # within (a continuous joint has no limit)
        [0.0, -0.2, 0.0],     # 0.2 below the hinge's lower limit
        [0.0, 0.62, 0.13],    # 0.02 above (within the tolerance) and 0.03 above
        [0.0, 0.7, np.nan],   # 0.1 above; no value for the slide
    ])
    excursions = limit_excursions(URDF, states)
    assert excursions.largest == pytest.approx({"hinge": 0.2, "slide": 0.03})
    assert excursions.worst == ("hinge", pytest.approx(0.2))
    assert excursions.share == pytest.approx(2 / 4)   # samples 1 and 3 are past by > 0.05
    assert excursions.samples == 4 and excursions.tolerance == TOLERANCE


def test_only_the_samples_from_the_start_count():
    states = series(("hinge",), [[-0.5], [0.1], [-0.1]])   # stamps 0, 10 and 20 ms
    excursions = limit_excursions(URDF, states, start_ns=10_000_000)
    assert excursions.largest == pytest.approx({"hinge": 0.1})
    assert excursions.samples == 2 and excursions.share == pytest.approx(0.5)
    assert limit_excursions(URDF, states, start_ns=30_000_000) is None


def test_no_limited_joint_in_the_states_gives_none():
    assert limit_excursions(URDF, series(("wheel",), [[1.0]])) is None
    assert limit_excursions(URDF, series(("hinge",), np.zeros((0, 1)))) is None


def test_analyze_reports_them_and_names_a_urdf_that_is_not_xml():
    run = RunData(path=None, namespace="/", complete=True, damage=None, message_count=2,
                  joint_states=series(("hinge",), [[0.0], [-0.3]]), robot_description=URDF)
    report = analyze(run)
    assert report.limits.largest == pytest.approx({"hinge": 0.3})
    assert summary(report)["joint_limits"]["share_past"] == pytest.approx(0.5)
    assert "joints past their limits: 50.0% of the 2 joint_states samples more than 0.05 " \
           "rad; furthest hinge, 0.300 rad" in summary_text(report)
    run.joint_states = series(("hinge",), [[0.0], [0.6]])
    assert "0.05 rad; none past" in summary_text(analyze(run))
    run.robot_description = "<robot"
    report = analyze(run)
    assert report.limits is None
    assert any(m.startswith("robot_description is not XML") and
               m.endswith("joint limits not available") for m in report.missing)
