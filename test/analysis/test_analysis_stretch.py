"""The measured stretch: the feet's reach from the URDF, the start line past the start pad,
and ``analyze --measure-from pad_exit`` (mt_robot.analysis.stretch, report)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mt_robot.analysis.report import Options, analyze
from mt_robot.analysis.run import load_run
from mt_robot.analysis.stretch import flat_pad, foot_reach, pad_exit_distance
from mt_robot.analysis.synthetic import SyntheticRun, write_synthetic_bag
from mt_robot.contract.description import load_robot
from mt_robot.tools import cli

RUN = SyntheticRun(n_modules=2, cycles=6)


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    return write_synthetic_bag(tmp_path_factory.mktemp("bags") / "run", RUN)


def on_pad_terrain(run, pad_x_max: float):
    """``run`` as if the simulator had recorded it on a terrain whose start pad ends at
    ``pad_x_max``."""
    run.sim_settings = {"terrain": {"pad": [pad_x_max - 5, pad_x_max, -1, 1], "block_size": 1.0,
                                    "extent": [pad_x_max - 10, pad_x_max + 10, -5, 5]}}
    return run


@pytest.mark.parametrize("n_modules", [2, 3, 8])
def test_the_feet_reach_is_the_chain_to_the_rear_foot_laid_end_to_end(n_modules):
    """From the head: half a module to the first yaw joint, a module length to each next
    one, half a module back and the side offset to the rear hip, the two halves of the leg
    and the foot sphere's radius. No pose is longer (the zero pose's distance is not a
    bound: pybullet put feet up to 3.9 cm behind it)."""
    robot = load_robot(n_modules)
    leg, module = robot.leg, robot.module
    hip = math.hypot(module.length / 2, module.width / 2 + leg.radius)
    expected = (module.length / 2 + (n_modules - 2) * module.length + hip + leg.length
                + leg.foot_radius)
    assert foot_reach(robot.to_urdf(), tuple(robot.leg_names)) == pytest.approx(expected)
    front = foot_reach(robot.to_urdf(), tuple(robot.leg_names[:2]))
    assert front == pytest.approx(module.width / 2 + leg.radius + leg.length
                                  + leg.foot_radius)
    stance = math.hypot((n_modules - 1) * module.length, module.width / 2 + leg.radius
                        + leg.length * math.sin(leg.sprawl)) + leg.foot_radius
    assert expected > stance + 0.05   # what the zero pose would have given


def test_a_urdf_without_the_legs_parts_is_named():
    robot = load_robot(2)
    with pytest.raises(ValueError, match="robot_description has no joint leg_9_left_lift"):
        foot_reach(robot.to_urdf(), ("leg_9_left",))
    with pytest.raises(ValueError, match=r"robot_description is not XML \(no element found"):
        foot_reach(robot.to_urdf()[:-20], ("leg_0_left",))
    with pytest.raises(ValueError, match="robot_description: sphere radius 'big' is not a "
                                         "number"):
        foot_reach(robot.to_urdf().replace('radius="0.012"', 'radius="big"'), ("leg_0_left",))
    no_spheres = robot.to_urdf().replace('<sphere radius="0.012"', '<box size="0.01 0.01 0.01"')
    with pytest.raises(ValueError, match="no foot sphere below leg_0_left_lift"):
        foot_reach(no_spheres, ("leg_0_left",))


def test_the_start_line_is_the_reach_past_the_pads_far_edge():
    pad = (-1.3, 0.2, -0.3, 0.3)
    assert pad_exit_distance(pad, 0.25, 0.0, 1.0) == pytest.approx(0.45)
    assert pad_exit_distance(pad, 0.25, 0.05, 1.0) == pytest.approx(0.40)
    assert pad_exit_distance(pad, 0.25, 0.0, -1.0) == pytest.approx(1.55)   # backward: x_min
    assert pad_exit_distance(pad, 0.25, 0.6, 1.0) == 0.0                   # already past


GRID = {"extent": [-1.3, 4.8, -0.8, 0.8], "block_size": 0.1}


@pytest.mark.parametrize("terrain, pad", [
    (None, None), ("flat", None), ({**GRID, "pad": [0, 1]}, None),
    ({**GRID, "pad": [0, 1, True, 2]}, None), ({**GRID, "pad": [0, 1, 0, "x"]}, None),
    ({"pad": [-1.3, 0.2, -0.3, 0.3]}, None), ({**GRID, "block_size": 0, "pad": [0, 1, 0, 1]}, None),
    ({**GRID, "pad": [-1.3, 0.2, -0.3, 0.3]}, (-1.3, 0.2, -0.3, 0.3)),
    # every block the pad overlaps is flat: its edges go out to the block grid
    ({**GRID, "pad": [-1.25, 0.14, -0.25, 0.31]}, (-1.3, 0.2, -0.3, 0.4)),
])
def test_the_flat_pad_is_read_from_the_terrain_settings(terrain, pad):
    found = flat_pad(terrain)
    assert found == pad if pad is None else found == pytest.approx(pad, abs=1e-12)


def test_from_the_pad_exit_only_what_follows_the_start_line_is_measured(bag):
    everything = analyze(load_run(bag), Options(distances=(0.05, 5.0)))
    reach = foot_reach(load_run(bag).robot_description, everything.legs)
    line = 0.1   # m of the head's displacement: the run moves 0.3 m in its 6 cycles
    run = on_pad_terrain(load_run(bag), line - reach)
    report = analyze(run, Options(distances=(0.05, 5.0), measure_from="pad_exit"))
    assert not report.missing and report.stretch_offset == pytest.approx(line)
    times, displacement = report.transport
    start = (report.stretch_start - report.t0) / 1e9
    assert np.interp(start, times, displacement) == pytest.approx(line, abs=1e-9)
    assert 0 < start < times[-1]
    assert report.bacs == [b for b in everything.bacs if b.start >= report.stretch_start]
    assert report.cycles == [c for c in everything.cycles if c.start >= report.stretch_start]
    assert 0 < len(report.bacs) < len(everything.bacs) and report.cycles
    (d1, t1), (d2, t2) = report.transport_times
    assert (d1, d2) == (0.05, 5.0) and t2 is None
    assert np.interp(start + t1, times, displacement) == pytest.approx(line + 0.05, abs=1e-9)
    assert report.loss.n == len(report.observed)
    # the joints past their limits too: the joint_states samples from the line on
    states = run.joint_states
    assert report.limits.samples == np.count_nonzero(states.stamps >= report.stretch_start)
    assert 0 < report.limits.samples < everything.limits.samples


def test_a_robot_that_never_left_the_pad_has_nothing_measured(bag):
    run = on_pad_terrain(load_run(bag), 2.0)
    report = analyze(run, Options(distances=(0.05,), measure_from="pad_exit"))
    assert report.bacs == [] and report.cycles == [] and report.stretch_start is None
    assert report.transport_times == [(0.05, None)] and report.limits is None
    assert len(report.missing) == 1 and report.missing[0].startswith(
        "--measure-from pad_exit: the robot never reached the start line (its feet reach "
        "0.245 m from the head: the head had to travel 2.245 m, it travelled 0.")


def test_without_a_pad_the_stretch_is_unknown_and_said_so(bag, tmp_path, capsys):
    out = tmp_path / "report"
    assert cli.main(["analyze", str(bag), "--out", str(out), "--measure-from", "pad_exit",
                     "--no-progress"]) == 1   # a partial report
    printed = capsys.readouterr().out
    assert "T[0.1 m]" not in printed   # not known, rather than not reached
    assert ("missing: --measure-from pad_exit: sim_settings has no terrain pad (not a "
            "simulator's bag?): no bacs, cycles or transport times measured") in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["measured_from"] == {"rule": "pad_exit", "time": None, "displacement": 0.0}
    assert summary["bacs"]["intended"] == 0


def test_the_cli_says_where_the_stretch_starts(tmp_path, capsys):
    robot = load_robot(2)
    reach = foot_reach(robot.to_urdf(), tuple(robot.leg_names))
    bag = write_synthetic_bag(tmp_path / "run", RUN)
    run = on_pad_terrain(load_run(bag), 0.1 - reach)
    report = analyze(run, Options(measure_from="pad_exit"))
    from mt_robot.analysis import output
    text = output.summary_text(report)
    assert (f"measured from the start line past the start pad: t = "
            f"{report.stretch_start / 1e9:.3f} s, the head 0.100 m from its start") in text
    assert output.summary(report)["measured_from"]["time"] == report.stretch_start / 1e9
