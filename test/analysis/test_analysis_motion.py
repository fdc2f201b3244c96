"""The level a swinging signal keeps: ``motion.period_mean`` (pure), by which the
experiment rows measure the heading and lateral position a run ended at."""
import math

import numpy as np
import pytest

from mt_robot.analysis.motion import NS, period_mean

PERIOD = 2 * NS
STAMPS = np.arange(0, 7 * NS + 1, NS // 60)   # 60 Hz, as the bridge publishes odom


@pytest.mark.parametrize("end", [6 * NS, 6 * NS + NS // 3, 7 * NS])
def test_a_swing_of_one_period_averages_to_its_level(end):
    swing = 0.1 + 0.3 * np.sin(2 * math.pi * STAMPS / PERIOD + 0.4)
    level = period_mean(STAMPS, swing, 0, end, PERIOD)
    assert level == pytest.approx(0.1, abs=1e-4)
    # where it stopped in the swing is far from that level at all three ends
    assert abs(float(np.interp(end, STAMPS, swing)) - 0.1) > 0.1


def test_a_ramp_averages_to_its_value_half_a_period_before_the_end():
    ramp = 0.5 * STAMPS / NS
    assert period_mean(STAMPS, ramp, 0, 5 * NS + 7, PERIOD) == \
        pytest.approx(0.5 * (5 * NS + 7 - PERIOD / 2) / NS, rel=1e-12)


def test_a_run_shorter_than_a_period_averages_from_its_start():
    ramp = 0.5 * STAMPS / NS
    start = 4 * NS + NS // 2
    assert period_mean(STAMPS, ramp, start, 5 * NS, PERIOD) == pytest.approx(0.5 * 4.75)


def test_a_run_that_ends_at_its_start_gives_the_value_there():
    ramp = 0.5 * STAMPS / NS
    assert period_mean(STAMPS, ramp, 3 * NS, 3 * NS, PERIOD) == pytest.approx(1.5)
    assert period_mean(STAMPS, ramp, 4 * NS, 3 * NS, PERIOD) == pytest.approx(1.5)
