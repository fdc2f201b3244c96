"""The bench harness (mt_robot.common.benchmark): timing, medians, the target line, options."""
from __future__ import annotations

import argparse
import os
import time

import pytest

from mt_robot.common import benchmark
from mt_robot.common.benchmark import Timing


def busy(seconds: float) -> int:
    """Spin the CPU for ``seconds`` of wall time; the loop count."""
    end, count = time.perf_counter() + seconds, 0
    while time.perf_counter() < end:
        count += 1
    return count


def test_timed_returns_positive_wall_and_cpu_seconds_and_the_result():
    timing, count = benchmark.timed(busy, 0.05)
    assert count > 0
    assert 0.05 <= timing.wall < 5.0
    assert 0.0 < timing.cpu <= timing.wall + 0.01  # one thread busy: CPU about the wall time


def test_timed_counts_a_sleep_as_wall_time_but_not_cpu_time():
    timing, _ = benchmark.timed(time.sleep, 0.1)
    assert timing.wall >= 0.1
    assert timing.cpu < 0.05


def test_timed_runs_pass_each_run_its_index():
    runs = benchmark.timed_runs(3, lambda k: k * 10)
    assert [result for _, result in runs] == [0, 10, 20]
    assert all(timing.wall > 0 for timing, _ in runs)


@pytest.mark.parametrize("values, expected", [([3.0], 3.0), ([5.0, 1.0, 4.0], 4.0),
                                              ([4.0, 1.0, 2.0, 8.0], 3.0),
                                              ((x for x in (9.0, 7.0, 8.0)), 8.0)])
def test_median_is_the_middle_value_or_the_mean_of_the_middle_two(values, expected):
    assert benchmark.median(values) == expected


def test_median_of_no_runs_is_an_error_saying_so():
    with pytest.raises(ValueError, match="no run"):
        benchmark.median([])


def test_median_timing_takes_wall_and_cpu_medians_each_on_its_own():
    timings = [Timing(1.0, 0.2), Timing(3.0, 0.1), Timing(2.0, 0.9)]
    assert benchmark.median_timing(timings) == Timing(2.0, 0.2)


def test_median_rate_is_the_median_of_the_runs_rates():
    timings = [Timing(2.0, 0.0), Timing(1.0, 0.0), Timing(4.0, 0.0), Timing(0.5, 0.0)]
    # rates 50, 100, 25, 200: the mean of the middle two
    assert benchmark.median_rate(100, timings) == 75.0


def test_median_ratio_takes_each_runs_ratio_so_a_change_of_speed_between_runs_cancels():
    # raw stepping and trial of five runs: two slow, one in which the machine sped up
    # between the two, two fast; each run's raw / trial is 0.9 but the one that straddles
    raw = [0.459, 0.459, 0.459, 0.261, 0.261]
    trial = [0.51, 0.51, 0.29, 0.29, 0.29]
    assert benchmark.median_ratio(raw, trial) == pytest.approx(0.9)
    assert benchmark.median(raw) / benchmark.median(trial) > 1.5   # what separate medians say


def test_median_ratio_needs_a_reference_for_every_figure():
    with pytest.raises(ValueError, match="3 figures for 2 references: each run measures both"):
        benchmark.median_ratio([1.0, 2.0, 3.0], iter([1.0, 2.0]))


@pytest.mark.parametrize("value, shown, verdict", [
    (0.75, "0.75", "met"), (0.9, "0.90", "met"), (0.7, "0.70", "missed"),
    (0.7499, "0.7499", "missed")])   # not "0.75 (target >= 0.75): missed"
def test_a_lower_bound_is_met_at_or_above_it(value, shown, verdict):
    assert benchmark.against_target("bridge/raw", value, 0.75) == \
        f"bridge/raw: {shown} (target >= 0.75): {verdict}"


@pytest.mark.parametrize("value, shown, verdict", [
    (150.0, "150.0", "met"), (90.0, "90.0", "met"), (150.1, "150.1", "missed"),
    (150.04, "150.04", "missed")])
def test_an_upper_bound_is_met_at_or_below_it(value, shown, verdict):
    line = benchmark.against_target("CPU per tick", value, 150, at_most=True, unit="us",
                                    spec=".1f")
    assert line == f"CPU per tick: {shown} us (target <= 150 us): {verdict}"


def test_the_target_line_carries_its_note_and_a_large_target_with_separators():
    line = benchmark.against_target("codec pack rate", 1_139_473.4, 200_000,
                                    unit="frames/s", spec=",.0f", note="3 runs")
    assert line == ("codec pack rate: 1,139,473 frames/s (3 runs; target >= 200,000 "
                    "frames/s): met")


def test_reference_lines_align_the_rates_and_give_the_ratio():
    lines = benchmark.reference_lines(("bare", 2000.0), ("ours, longer", 1500.0), "msg/s")
    assert lines == ["  bare                2000 msg/s",
                     "  ours, longer        1500 msg/s   ratio 0.75"]


def parser_with_runs() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bench")
    benchmark.add_runs(parser, 3, "timed runs", aliases=("--repeats",))
    return parser


def test_runs_defaults_and_takes_its_alias():
    assert parser_with_runs().parse_args([]).runs == 3
    assert parser_with_runs().parse_args(["--repeats", "5"]).runs == 5
    assert parser_with_runs().parse_args(["--runs", "20"]).runs == 20


@pytest.mark.parametrize("argv, message", [
    (["--runs", "0"], "argument --runs/--repeats: '0' is not allowed; expected an integer "
                      "from 1 to 20"),
    (["--runs", "21"], "argument --runs/--repeats: '21' is not allowed; expected an integer "
                       "from 1 to 20"),
    (["--repeats", "many"], "argument --runs/--repeats: 'many' is not allowed; expected an "
                            "integer from 1 to 20"),
])
def test_a_bad_value_is_one_line_naming_option_value_and_range(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        parser_with_runs().parse_args(argv)
    assert exit_info.value.code == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert error == f"bench: error: {message}"


def test_wait_for_returns_once_the_condition_holds():
    calls = []
    benchmark.wait_for(lambda: calls.append(1) or len(calls) >= 3, 5.0, "three calls")
    assert len(calls) == 3


def test_wait_for_names_what_it_waited_for_after_the_timeout():
    start = time.monotonic()
    with pytest.raises(benchmark.BenchError, match="timed out after 0.2 s waiting for the node"):
        benchmark.wait_for(lambda: False, 0.2, "the node")
    assert time.monotonic() - start >= 0.2


def test_keep_ros_local_forces_localhost_and_keeps_a_domain_already_set(monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    benchmark.keep_ros_local()
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert os.environ["ROS_DOMAIN_ID"] == "42"


def test_keep_ros_local_picks_a_bench_domain_when_none_is_set(monkeypatch):
    monkeypatch.delenv("ROS_DOMAIN_ID")
    benchmark.keep_ros_local()
    assert 200 <= int(os.environ["ROS_DOMAIN_ID"]) < 230
