"""An in-process experiment trial against the real nodes, and its bag read by ``analyze``
(mt_sim_bridge.experiment.trial, measure).

The same trial (N, terrain, seed, gait, lock-step) run through ``matter-transport bringup
--sim --record`` and in this process must give the same odometry bit for bit, and the same
latched documents, topic types and offered QoS in the bag.
"""
import json
import os

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from mt_robot.analysis.bacs import Bac
from mt_robot.analysis.cli import run as analyze_run
from mt_robot.analysis.report import Options, analyze
from mt_robot.analysis.run import load_run
from mt_robot.bag.reader import BagReader
from mt_robot.tools.cli import build_parser
from mt_robot.contract.paths import config_file
from mt_sim_bridge.experiment import trial as trial_module
from mt_sim_bridge.experiment.measure import bacs_per_pair, run_job, trial_fields
from mt_sim_bridge.experiment.trial import (TOPICS, TrialBag, TrialSpec, build_stack,
                                               simulate)
from test_support.processes import NodeProcess

# 10 periods: the span for the equivalence (20 s of sim time, about 7 s here)
N, RUGOSITY, SEED, PERIODS = 3, 0.17, 5, 10


def messages(bag) -> tuple[dict, dict]:
    """The bag's topics by name and its messages by topic."""
    by_topic = {}
    with BagReader(bag) as reader:
        for message in reader.messages():
            by_topic.setdefault(message.topic.name, []).append(message)
        topics = {topic.name: topic for topic in reader.topics.values()}
    return topics, by_topic


@pytest.mark.ros
def test_in_process_trial_gives_the_nodes_odometry_bit_for_bit(tmp_path):
    params = yaml.safe_load(config_file("matter_transport.yaml").read_text())
    params["sim_bridge_node"]["ros__parameters"].update(rugosity=RUGOSITY, terrain_seed=SEED)
    params_path = tmp_path / "params.yaml"
    params_path.write_text(yaml.safe_dump(params))
    nodes_bag = tmp_path / "nodes"
    bringup = NodeProcess("matter-transport", "bringup", "--sim", "--params", str(params_path),
                          "--n-modules", str(N), "--periods", str(PERIODS), "--record",
                          str(nodes_bag), "--log-dir", str(tmp_path / "logs"), "--quiet")
    try:
        assert bringup.wait(timeout=180) == 0, bringup.output()
    finally:
        bringup.stop()
    trial = TrialSpec("default", (), N, RUGOSITY, SEED, "uniform", (4.0,), PERIODS)
    result = simulate(trial, build_stack(trial, params_path), tmp_path / "in_process")
    assert result.outcome == "stalled" and result.start_ns > 0

    topics, recorded = messages(nodes_bag)
    own_topics, own = messages(tmp_path / "in_process")
    # The bridge held sim time at 0 until the recorder had every topic (wait_for_recorder):
    # the recording has the whole trial, byte for byte ours.
    for name in ("/odom", "/joint_commands", "/joint_states", "/contacts/intended",
                 "/contacts/measured"):
        assert [m.data for m in recorded[name]] == [m.data for m in own[name]], name
    for name in ("/robot_description", "/gait_parameters", "/sim_settings"):
        ours = [m.data for m in own[name]]   # latched: the recorder has the last, or all
        assert recorded[name][-1].data == ours[-1], name
        assert all(m.data in ours for m in recorded[name]), name
    ours, theirs = (json.loads(messages["/trial_summary"][-1].data[8:].rstrip(b"\0"))
                    for messages in (own, recorded))
    for wall_clock in ("real_time_factor", "cpu_factor"):   # None here: no wall time
        assert ours.pop(wall_clock) is None and theirs.pop(wall_clock) > 0
    assert ours == theirs and ours["outcome"] == "completed"
    for name in TOPICS:   # the recorder offers the profiles of the publishers it saw
        ours, theirs = own_topics[name], topics[name]
        assert (ours.type, ours.definition, ours.type_hash, set(ours.qos_profiles)) == \
            (theirs.type, theirs.definition, theirs.type_hash, set(theirs.qos_profiles)), name


def test_analyze_reads_an_experiment_bag(tmp_path, capsys):
    trial = TrialSpec("default", (), 2, 0.17, 1, "uniform", (0.25,), 3)
    row = run_job(trial, str(tmp_path), 0.1)
    bag = tmp_path / row["bag"]
    assert (bag / "metadata.yaml").is_file() and row["outcome"] in ("reached", "stalled")
    args = build_parser(["analyze"]).parse_args(
        ["analyze", str(bag), "--out", str(tmp_path / "report"), "--no-progress",
         "--v-open", str(0.1 / build_stack(trial).gait.period)])
    assert analyze_run(args) == 0   # nothing missing, the bag complete
    printed = capsys.readouterr().out
    assert "missing:" not in printed and "problem:" not in printed
    assert f"b-hat = {row['b_hat']:.3f}" in printed
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert summary
    assert len(row["tau_u_ratio"]) > 0 and len(row["v_over_v_open"]) > 0


@pytest.mark.parametrize("measure_from", ["gait_start", "pad_exit"])
def test_the_collected_run_is_what_load_run_reads_from_the_bag(tmp_path, measure_from):
    """Rows are measured on the arrays collected while the bag was written; they must be
    what the analysis reads back from the bag itself."""
    trial = TrialSpec("default", (), 3, 0.17, 2, "uniform", (0.25,), 4,
                      measure_from=measure_from)
    stack = build_stack(trial)
    result = simulate(trial, stack, tmp_path / "bag")
    collected, from_bag = result.run, load_run(tmp_path / "bag")
    for kind in ("intended", "measured", "joint_states"):
        a, b = getattr(collected, kind), getattr(from_bag, kind)
        assert a.names == b.names and np.array_equal(a.stamps, b.stamps), kind
        assert np.array_equal(a.log_times, b.log_times), kind
        assert np.array_equal(a.position, b.position, equal_nan=True), kind
        assert np.array_equal(a.effort, b.effort, equal_nan=True), kind
    for field in ("stamps", "x", "y", "yaw"):
        assert np.array_equal(getattr(collected.odom, field), getattr(from_bag.odom, field))
    for field in ("gait_parameters", "sim_settings", "trial_summary", "robot_description",
                  "message_count", "topics", "complete"):
        assert getattr(collected, field) == getattr(from_bag, field), field
    options = Options(v_open=0.05, distances=trial.distances, measure_from=measure_from)
    period, length = stack.gait.period, stack.robot.body_length
    row = trial_fields(trial, result, analyze(collected, options), period, 0.1, length)
    assert row == trial_fields(trial, result, analyze(from_bag, options), period, 0.1, length)
    assert row["periods_to"]["0.25"] is not None and row["b_hat"] is not None


class OdomSource:
    """A source of laid-out /odom messages that never holds any."""

    topics = ("/odom",)

    def take(self) -> dict:
        return {}


def test_a_topic_a_source_lays_out_is_not_also_written_one_by_one(tmp_path):
    """A topic's messages come all from a source of lay_out or all by write(): its
    sequence numbers are counted a table at a time, so a mix would number them wrong."""
    bag = TrialBag(tmp_path / "bag")
    bag.lay_out(OdomSource())
    with pytest.raises(ValueError, match="/odom: its messages come from a source of lay_out"):
        bag.write("/odom", b"\x00\x01\x00\x00", 0)
    bag.write("/sim_settings", b"\x00\x01\x00\x00\x01\x00\x00\x00\x00\x00\x00\x00", 0)
    bag.close()
    assert bag.writer.message_count == 1


@pytest.mark.parametrize("overrides", [(), (("feedback", True),)], ids=["open", "feedback"])
def test_a_trial_written_in_many_batches_is_the_same_bag(tmp_path, monkeypatch, overrides):
    """A trial short enough for one batch at close and the same trial written 97 messages
    at a time (tables cut across a tick's and a state sample's messages, chunks ending
    mid-batch) give the same file bytes and the same collected run."""
    trial = TrialSpec("default", overrides, 3, 0.17, 1, "uniform", (4.0,), 4)
    stack = build_stack(trial)
    batches = []
    write_pending = TrialBag._write_pending

    def counted(bag):
        batches.append(bag._count)
        write_pending(bag)

    monkeypatch.setattr(TrialBag, "_write_pending", counted)
    whole = simulate(trial, stack, tmp_path / "whole" / "bag")
    assert len(batches) == 1, batches   # the whole trial at close
    monkeypatch.setattr(TrialBag, "BATCH", 97)
    cut = simulate(trial, stack, tmp_path / "cut" / "bag")
    assert len(batches) > 10 and all(count >= 97 for count in batches[1:-1]), batches
    with open(tmp_path / "cut" / "bag" / "bag_0.mcap", "rb") as stream:
        assert len(make_reader(stream).get_summary().chunk_indexes) >= 2
    for name in ("bag_0.mcap", "metadata.yaml"):   # the bag's name is in both
        assert (tmp_path / "whole" / "bag" / name).read_bytes() == \
            (tmp_path / "cut" / "bag" / name).read_bytes(), name
    for kind in ("intended", "measured", "joint_states"):
        a, b = getattr(whole.run, kind), getattr(cut.run, kind)
        assert np.array_equal(a.stamps, b.stamps) and np.array_equal(a.position, b.position)
    assert np.array_equal(whole.run.odom.x, cut.run.odom.x)


def test_on_flat_ground_the_row_has_no_turn_though_the_head_swings(tmp_path):
    """The head yaws with the body's wave; the row's heading change and lateral drift are
    the levels it swings about at the end (README.md, "Experiments"), which on flat ground
    stay where they started."""
    trial = TrialSpec("default", (), 3, 0.0, 0, "uniform", (4.0,), 3)
    row = run_job(trial, str(tmp_path), 0.1)
    odom = load_run(tmp_path / row["bag"]).odom
    period_ns = round(build_stack(trial).gait.period * 1e9)
    last_period = odom.stamps >= odom.stamps[-1] - period_ns
    swing = np.ptp(np.unwrap(odom.yaw)[last_period])
    assert swing > 0.4   # rad, peak to peak over the last period
    assert abs(row["heading_change"]) < 0.05 * swing
    assert abs(row["lateral_drift"]) < 0.04   # m, over 0.6 m of travel (N = 3: 0.023)


def test_the_row_says_how_far_the_joints_went_past_their_limits(tmp_path):
    """On rough ground feet landing on block edges press the knees a little past their stop
    at 0 (docs/sim.md, "The knees' hard stop"): the row's figures are those of the bag's
    joint_states from the gait's start (the measured stretch of a gait_start trial)
    against the bag's URDF, recomputed here from the knees alone, the joints that go past
    (0.16 rad at most, and more than 0.05 rad in 4 % of the samples, in this trial)."""
    trial = TrialSpec("default", (), 3, 0.32, 3, "uniform", (4.0,), 3)
    row = run_job(trial, str(tmp_path), 0.1)
    run = load_run(tmp_path / row["bag"])
    robot = build_stack(trial).robot
    states = run.joint_states
    start_ns = round(run.gait_parameters[-1][1]["start_time"] * 1e9)
    knees = states.position[states.stamps >= start_ns][
        :, [states.names.index(n) for n in robot.knee_joint_names]]
    assert 0 < len(knees) < len(states)
    past = np.maximum(-knees, knees - robot.leg.compliance_upper)
    assert row["past_limit_max"] == pytest.approx(past.max()) and past.max() > 0.05
    share = np.mean((past > 0.05).any(axis=1))
    assert row["past_limit_share"] == pytest.approx(share) and share > 0


def test_the_row_says_how_much_of_the_terrains_load_is_off_the_feet(tmp_path):
    """On flat ground only the feet touch; on R_g = 0.32 the modules and upper legs rest on
    blocks at times (6 % of the normal force in this trial)."""
    flat, rough = (run_job(TrialSpec("default", (), 3, rugosity, 3, "uniform", (4.0,), 3),
                           str(tmp_path / str(rugosity)), 0.1)
                   for rugosity in (0.0, 0.32))
    assert flat["body_load_share"] == 0.0
    assert 0.02 < rough["body_load_share"] < 0.2


def test_a_trial_whose_world_cannot_be_made_leaves_its_bag_closed(tmp_path, monkeypatch):
    """A worker runs trial after trial: one that fails before it steps (the terrain or the
    world cannot be made) must not keep its bag's file open."""
    def no_world(*args):
        raise RuntimeError("no world")

    monkeypatch.setattr(trial_module, "SimSession", no_world)
    trial = TrialSpec("default", (), 3, 0.17, 0, "uniform", (4.0,), 2)
    with pytest.raises(RuntimeError, match="no world") as raised:
        simulate(trial, build_stack(trial), tmp_path / "bag")
    # while the error is held (its traceback holds the trial's frame, so its locals)
    assert raised.traceback and not [p for p in open_paths() if p.startswith(str(tmp_path))]


def open_paths() -> list[str]:
    """The paths of this process's open file descriptors."""
    paths = []
    for fd in os.listdir("/proc/self/fd"):
        try:
            paths.append(os.readlink(f"/proc/self/fd/{fd}"))
        except OSError:   # the listing's own descriptor, closed by now
            pass
    return paths


def test_a_references_v_open_is_its_steady_cycles_median_speed(tmp_path):
    """v_open leaves out the cycle of the start ramp (from rest, slower) and takes the
    median of the rest, not the analysis's 90 % quantile of every cycle."""
    trial = TrialSpec("default", (), 3, 0.0, 0, "uniform", (0.6,), 4, reference=True)
    fields = run_job(trial, str(tmp_path), None)
    gait = build_stack(trial).gait
    report = analyze(load_run(tmp_path / fields["bag"]), Options())
    velocities = [c.velocity for c in report.cycles]
    assert len(velocities) == 4 and report.cycles[1].start >= report.t0 + gait.ramp_time * 1e9
    assert velocities[0] < 0.9 * min(velocities[1:])   # the ramp
    assert fields["v_open"] == pytest.approx(np.median(velocities[1:]) * gait.period)


def test_bacs_are_counted_per_leg_pair_head_first():
    """Observed bacs count to their leg's module, lost ones twice (observed and lost), and
    unobserved ones (no contact samples then) not at all."""
    def bac(leg_index, tau_u):
        return Bac(f"leg_{leg_index // 2}_{('left', 'right')[leg_index % 2]}", leg_index,
                   0, 0, 10, None if not tau_u else 0, tau_u)
    bacs = [bac(0, 5), bac(1, 0), bac(2, 7), bac(5, 0), bac(5, 0), bac(4, None)]
    assert bacs_per_pair(bacs, 3) == ([2, 1, 2], [1, 0, 2])


def test_from_the_pad_exit_the_cap_counts_from_the_start_line(tmp_path):
    """With ``pad_exit`` the distances and the period cap count from the time the head
    crosses the start line (the pad's end, 0.2 m, plus the feet's reach, 0.345 m for
    N = 3): a robot that does not reach D stalls period_cap periods after the crossing,
    and its row's figures are of the stretch from there."""
    trial = TrialSpec("default", (), 3, 0.17, 0, "uniform", (4.0,), 4, measure_from="pad_exit")
    stack = build_stack(trial)
    row = run_job(trial, str(tmp_path), 0.1)
    assert row["outcome"] == "stalled" and row["periods_to"] == {"4": None}
    sample = 1 / (stack.config.publish_rate * stack.gait.period)   # periods
    assert 4 <= row["periods_run"] < 4 + 1.01 * sample
    report = analyze(load_run(tmp_path / row["bag"]),
                     Options(distances=trial.distances, measure_from="pad_exit"))
    assert report.stretch_offset == pytest.approx(0.2 + 0.3448, abs=1e-3)
    assert row["run_up_periods"] == pytest.approx(
        (report.stretch_start - report.t0) / (stack.gait.period * 1e9))
    assert row["b_hat"] == report.loss.b_hat and len(row["tau_u_ratio"]) == report.loss.n
    # each leg pair's bacs, by the legs' names (leg_<module>_<side>)
    observed = [b for b in report.bacs if b.observed]
    assert sum(row["bacs_per_pair"]) == report.loss.n == len(observed)
    for module in range(3):
        pair = [b for b in observed if b.leg.startswith(f"leg_{module}_")]
        assert row["bacs_per_pair"][module] == len(pair) > 0
        assert row["lost_per_pair"][module] == sum(b.lost for b in pair)
    times, displacement = report.transport
    moved = (displacement[-1] - report.stretch_offset) / stack.robot.body_length
    assert row["speed_bl_per_cycle"] == pytest.approx(moved / row["periods_run"])


def test_a_robot_that_never_reaches_the_start_line_stalls_with_nothing_measured(tmp_path):
    """An N = 2 robot walks 0.25 m in its 3 periods after the ramp on R_g = 0.17, short of
    its start line (0.44 m): stalled at the run-up's cap, 0 periods on the stretch."""
    trial = TrialSpec("default", (), 2, 0.17, 2, "uniform", (0.25,), 3, measure_from="pad_exit")
    stack = build_stack(trial)
    row = run_job(trial, str(tmp_path), 0.1)
    assert row["outcome"] == "stalled" and row["periods_run"] == 0.0
    assert row["run_up_periods"] is None and row["periods_to"] == {"0.25": None}
    assert row["b_hat"] is None and row["tau_u_ratio"] == [] and row["v_over_v_open"] == []
    assert row["bacs_per_pair"] == row["lost_per_pair"] == [0, 0]
    assert row["speed_bl_per_cycle"] is None and 0.2 < row["distance"] < 0.44
    end = load_run(tmp_path / row["bag"]).odom.stamps[-1] / 1e9
    assert stack.gait.ramp_time + 3 * stack.gait.period <= end < 7.0 + 1 / 60 + 1e-9


def test_a_stretch_shorter_than_a_period_has_no_speed(tmp_path):
    """On flat ground N = 3 walks 10 cm from the start line in half a period: a speed over
    part of a cycle would say where in the cycle it arrived (the head moves in jerks)."""
    trial = TrialSpec("default", (), 3, 0.0, 0, "uniform", (0.1,), 4, measure_from="pad_exit")
    row = run_job(trial, str(tmp_path), 0.1)
    assert row["outcome"] == "reached" and 0 < row["periods_run"] < 1
    assert row["speed_bl_per_cycle"] is None


def test_a_crossing_on_the_run_ups_last_sample_starts_the_stretch(tmp_path, monkeypatch):
    """The watch looks for the crossing before it ends the run-up: with the run-up cut to
    end on the very sample where the head crosses the start line, the trial goes on for
    period_cap periods from the crossing instead of stalling there."""
    trial = TrialSpec("default", (), 3, 0.17, 2, "uniform", (4.0,), 4, measure_from="pad_exit")
    first = run_job(trial, str(tmp_path / "first"), 0.1)
    run = load_run(tmp_path / "first" / first["bag"])
    crossing = analyze(run, Options(distances=(4.0,), measure_from="pad_exit")).stretch_start
    stamps = run.odom.stamps
    crossing_sample = int(stamps[stamps >= crossing][0]) * 1e-9   # the first sample past it
    watch_init = trial_module._Watch.__init__

    def short_run_up(self, *args):
        watch_init(self, *args)
        self.run_up_end = crossing_sample

    monkeypatch.setattr(trial_module._Watch, "__init__", short_run_up)
    row = run_job(trial, str(tmp_path / "cut"), 0.1)
    assert row["run_up_periods"] == first["run_up_periods"]
    assert row["periods_run"] == pytest.approx(first["periods_run"])
