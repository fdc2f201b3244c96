"""Contact feedback in the experiment engine: a spec's ``feedback`` gait (validated as
gait_node's parameters), the in-process trial running gait_node's controller
(mt_gait.feedback.GaitFeedback) on the bridge's contacts, its ``feedback/state``, its
determinism, and the report's speed comparison (mt_sim_bridge.experiment.report,
figures)."""
import json
import math

import numpy as np
import pytest
import yaml

from mt_gait.feedback import STATE_NAMES, ContactSource
from mt_robot.analysis.run import load_run
from mt_robot.bag.reader import BagReader
from mt_robot.contract.description import load_robot
from mt_robot.contract.paths import config_file
from mt_robot.ros.wire import JointStateReader
from mt_sim_bridge.experiment import figures, report
from mt_sim_bridge.experiment.measure import run_job
from mt_sim_bridge.experiment.spec import load_spec, parse_spec
from mt_sim_bridge.experiment.trial import TrialSpec, build_stack, simulate
from test_support.processes import NodeProcess

N, SEED, PERIODS = 4, 1, 4
FEEDBACK = (("feedback", True),)
MINIMAL = {"n_modules": [3], "rugosity": [0.0]}


def feedback_trial(rugosity: float) -> TrialSpec:
    """A short feedback trial that runs all its periods (its distance is never reached)."""
    return TrialSpec("feedback", FEEDBACK, N, rugosity, SEED, "uniform", (4.0,), PERIODS)


def states(bag) -> list:
    """The bag's ``feedback/state`` messages, decoded."""
    reader = JointStateReader()
    with BagReader(bag) as bags:
        return [reader.read(m.data) for m in bags.messages(["/feedback/state"])]


def amplitudes(bag) -> list[float]:
    """A_v of every ``gait_parameters`` document of the bag, in order."""
    return [document["vertical_amplitude"] for _, document in load_run(bag).gait_parameters]


@pytest.fixture(scope="module")
def rough(tmp_path_factory):
    """A feedback trial on R_g = 0.32: its result and bag."""
    bag = tmp_path_factory.mktemp("rough") / "bag"
    trial = feedback_trial(0.32)
    return simulate(trial, build_stack(trial), bag), bag


# ---------------------------------------------------------------- spec


def test_a_feedback_gait_takes_gait_nodes_feedback_parameters():
    spec = parse_spec({**MINIMAL, "gaits": {"fb": {"feedback": True, "feedback_gain": 2,
                                                   "feedback_window": 6,
                                                   "feedback_source": "effort"}}})
    assert spec.overrides("fb") == {"feedback": True, "feedback_gain": 2.0,
                                    "feedback_window": 6, "feedback_source": "effort"}
    stack = build_stack(TrialSpec("fb", tuple(sorted(spec.overrides("fb").items())), 3, 0.0,
                                  0, "uniform", (0.6,), 2))
    assert stack.feedback.settings.gain == 2.0 and stack.feedback.settings.window == 6
    assert stack.feedback.source == "effort"
    assert stack.feedback.settings.rate_limit == 0.05   # the params file's, as gait_node's
    assert build_stack(TrialSpec("d", (), 3, 0.0, 0, "uniform", (0.6,), 2)).feedback is None


def test_the_built_in_feedback_spec():
    spec = load_spec("feedback")
    assert spec.n_modules == (3, 4, 5, 6, 7, 8) and spec.rugosity == (0.17, 0.32)
    assert spec.seeds == tuple(range(10)) and 0.6 in spec.distances
    assert dict(spec.gaits) == {"default": (), "CM": (("vertical_amplitude", 0.3),),
                                "feedback": (("feedback", True),)}
    assert len(spec.grid()) == 360
    sweep = load_spec("feedback-cm")   # where the CM gait's A_v comes from
    assert sweep.n_modules == (6,) and sweep.rugosity == (0.32,)
    assert sweep.distances == spec.distances and sweep.period_cap == spec.period_cap


# ---------------------------------------------------------------- the trial


def test_feedback_raises_the_amplitude_on_rough_ground(rough):
    result, bag = rough
    assert result.outcome == "stalled"
    messages = states(bag)
    legs = load_robot(N).leg_names
    assert messages and all(m.names == (*legs, *STATE_NAMES) for m in messages)
    assert len(messages) >= PERIODS - 1   # one per period from a period after the start
    final = messages[-1].position[len(legs) + STATE_NAMES.index("vertical_amplitude")]
    assert final >= 0.15
    # every new A_v is cross-faded and republished on gait_parameters, as gait_node does
    published = amplitudes(bag)
    assert published[0] == 0.0 and published[-1] == pytest.approx(final)
    assert max(np.diff(published)) <= 0.05 * 2.0 + 1e-12   # the rate limit times a period


def test_feedback_stays_at_the_open_loop_amplitude_on_flat_ground(tmp_path):
    trial = feedback_trial(0.0)
    simulate(trial, build_stack(trial), tmp_path / "bag")
    values = [m.position[2 * N + STATE_NAMES.index("vertical_amplitude")]
              for m in states(tmp_path / "bag")]
    assert len(values) >= PERIODS - 1 and max(values) < 0.05


def test_feedback_state_is_gait_nodes_message(rough):
    """The bag's feedback/state is the JointState gait_node publishes as rclpy serializes
    it (the node sets the stamp, the names and ``position``): the same fields. Not the
    same bytes: rclpy leaves alignment padding unset and adds 8 bytes after the last
    field, where the trial writes zeros and nothing."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    _, bag = rough
    with BagReader(bag) as bags:
        raw = [m.data for m in bags.messages(["/feedback/state"])]
    for data, state in zip(raw, states(bag)):
        message = JointState(name=list(state.names), position=state.position.tolist())
        message.header.stamp.sec, message.header.stamp.nanosec = divmod(state.stamp_ns, 10**9)
        theirs = serialize_message(message)
        ours, decoded = JointStateReader().read(data), JointStateReader().read(theirs)
        assert (ours.stamp_ns, ours.frame_id, ours.names) == \
            (decoded.stamp_ns, decoded.frame_id, decoded.names)
        assert np.array_equal(ours.position, decoded.position, equal_nan=True)
        assert len(ours.velocity) == len(ours.effort) == len(decoded.effort) == 0


def test_contact_source_reads_a_message_by_names():
    source = ContactSource("contacts", ("a", "b"))
    assert source.contacts(("b", "a"), (0.2, 0.7), ()) == [True, False]   # by name
    assert source.contacts(("a",), (1.0,), ()) is None and source.missing(("a",)) == ["b"]
    assert source.contacts(("a", "b"), (1.0,), ()) is None                # values missing
    effort = ContactSource("effort", ("a", "b"), threshold=0.5)
    assert effort.topic == "joint_states"
    assert effort.contacts(("a_lift", "b_lift", "a_yaw"), (), (-0.6, 0.4, 9.0)) == \
        [True, False]


def test_the_feedback_bag_is_what_load_run_reads(rough):
    result, bag = rough
    from_bag = load_run(bag)
    assert result.run.topics == from_bag.topics and "/feedback/state" in from_bag.topics
    assert result.run.gait_parameters == from_bag.gait_parameters
    assert report.feedback_amplitudes(bag).tolist() == [
        m.position[2 * N + STATE_NAMES.index("vertical_amplitude")] for m in states(bag)]


@pytest.mark.ros
def test_the_in_process_controller_follows_the_nodes(tmp_path):
    """The same feedback trial through ``bringup --sim --record`` gives the same
    ``feedback/state`` bit for bit: the control updates at the same sim times with the same
    ratios, b-hat and A_v. Over DDS a contact sample the bridge published before a tick's
    ``/clock`` may still be on its way at that tick; gait_node on sim time waits for it
    (``SampleGrid``), as the in-process trial has it. Without that wait the nodes' first
    update strayed by up to 0.022 in the mean ratio (28 runs), one leg's contact change seen
    a tick late per 0.00104."""
    params = yaml.safe_load(config_file("matter_transport.yaml").read_text())
    params["sim_bridge_node"]["ros__parameters"].update(rugosity=0.32, terrain_seed=SEED)
    params["gait_node"]["ros__parameters"].update(feedback=True)
    params_path = tmp_path / "params.yaml"
    params_path.write_text(yaml.safe_dump(params))
    bringup = NodeProcess("matter-transport", "bringup", "--sim", "--params", str(params_path),
                          "--n-modules", str(N), "--periods", str(PERIODS), "--record",
                          str(tmp_path / "nodes"), "--log-dir", str(tmp_path / "logs"),
                          "--quiet")
    try:
        assert bringup.wait(timeout=180) == 0, bringup.output()
    finally:
        bringup.stop()
    trial = TrialSpec("fb", (), N, 0.32, SEED, "uniform", (4.0,), PERIODS)
    simulate(trial, build_stack(trial, params_path), tmp_path / "in_process")
    nodes, ours = states(tmp_path / "nodes"), states(tmp_path / "in_process")
    assert [m.stamp_ns for m in nodes] == [m.stamp_ns for m in ours] and len(ours) >= 3
    np.testing.assert_array_equal(np.array([m.position for m in nodes]),
                                  np.array([m.position for m in ours]))   # NaN equal to NaN
    assert ours[-1].position[2 * N + STATE_NAMES.index("vertical_amplitude")] > 0.1


def test_a_feedback_trial_is_deterministic(tmp_path):
    trial = TrialSpec("feedback", FEEDBACK, 3, 0.32, 2, "uniform", (0.2,), 3)
    rows = [run_job(trial, str(tmp_path / name), 0.1) for name in ("a", "b")]
    for row in rows:
        del row["wall_s"], row["cpu_s"]
    assert json.dumps(rows[0], sort_keys=True) == json.dumps(rows[1], sort_keys=True)


# ---------------------------------------------------------------- the report


def trial(gait: str, n: int, seed: int, speed: float | None) -> report.Trial:
    return report.Trial(f"{gait}-N{n}-R0.3-s{seed}", gait, n, 0.3, seed, "reached", 10.0,
                        {0.6: 10.0}, 0.1, "", speed_bl_per_cycle=speed)


def test_speed_comparison_against_the_baseline(tmp_path):
    trials = [trial("default", 4, s, v) for s, v in enumerate((0.1, 0.2, 0.3))] \
        + [trial("fb", 4, s, v) for s, v in enumerate((0.3, 0.3, 0.4, None))]
    results = report.Results(tmp_path, trials, (0.6,), spec={"gaits": {"fb": {"feedback": 1}}})
    base, fb = report.speed_comparisons(results)
    # default: mean 0.2, variance ((0.1)^2 + 0 + (0.1)^2) / 2 = 0.01
    assert (base.speeds.n, base.speeds.mean) == (3, pytest.approx(0.2))
    assert base.speeds.variance == pytest.approx(0.01) and base.gain == pytest.approx(0.0)
    # fb (the trial without a speed left out): mean 1/3, variance 1/300; gain 2/3, -2/3
    assert fb.speeds.n == 3 and fb.speeds.mean == pytest.approx(1 / 3)
    assert fb.speeds.sd == pytest.approx(math.sqrt(1 / 300))
    assert fb.gain == pytest.approx(2 / 3) and fb.variance_reduction == pytest.approx(2 / 3)
    table = report.speed_table(results)
    assert "| fb | 0.3 | 4 | 3 | 0.333 |" in table and "+67 %" in table
    paths = figures.speed(results, tmp_path)
    rows = (tmp_path / "speed.csv").read_text().splitlines()
    assert paths[0].stat().st_size > 0 and len(rows) == 3
    assert rows[2].startswith("fb,0.3,4,3,0.333")


def test_no_speed_and_a_single_seed_have_no_spread(tmp_path):
    assert report.trial_speeds([trial("d", 3, 0, None)]) == report.Speeds(0, None, None, None)
    one = report.trial_speeds([trial("d", 3, 0, 0.2)])
    assert (one.n, one.mean, one.sd, one.variance) == (1, 0.2, None, None)
