"""ClockTicker on sim time: ticks on the k * period grid of /clock, from the first grid
point after its creation, late ticks at once and never bunched."""
import threading

import pytest
import rclpy
from builtin_interfaces.msg import Time
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from mt_robot.ros.clock_ticker import ClockTicker
from test_support.ros import wait_until

pytestmark = pytest.mark.ros  # starts processes or DDS participants


PERIOD_NS = 10_000_000  # 100 Hz


@pytest.fixture
def ticking():
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("ticker_test", context=context, parameter_overrides=[
        Parameter("use_sim_time", value=True)])
    ticks, jumps = [], []
    ticker = ClockTicker(node, PERIOD_NS, ticks.append, on_error=pytest.fail,
                         on_jump=lambda old, new: jumps.append((old, new)))
    clock = node.create_publisher(Clock, "/clock", 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()

    def publish(ns):
        clock.publish(Clock(clock=Time(sec=ns // 10**9, nanosec=ns % 10**9)))
        wait_until(lambda: node.get_clock().now().nanoseconds == ns, 10, f"clock at {ns}")

    yield publish, ticks, jumps
    ticker.stop()
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.shutdown(context=context)
    thread.join(timeout=2.0)


def test_ticks_follow_the_grid_of_the_sim_clock(ticking):
    publish, ticks, _ = ticking
    expected = []
    # clock values of a 240 Hz lock-step bridge: ticks due at 10, 20, 30 ms
    for now, due in [(12_500_000, True), (20_833_333, True), (25_000_000, False),
                     (33_333_333, True), (37_500_000, False)]:
        publish(now)
        if due:
            expected.append(now)
            wait_until(lambda: len(ticks) == len(expected), 10, f"the tick at {now}")
        assert ticks == expected
    # far behind: one tick now, then the grid again; never a burst of missed ticks
    publish(100_000_000)
    wait_until(lambda: len(ticks) == len(expected) + 1, 10, "the late tick")
    publish(105_000_000)
    publish(110_000_000)
    wait_until(lambda: len(ticks) == len(expected) + 2, 10, "the next grid tick")
    assert ticks[-2:] == [100_000_000, 110_000_000]


def test_the_ticker_takes_clock_itself_without_the_executor():
    """A lock-step bridge waits for the tick at every command: the ticker reads /clock from
    its own subscription, so it ticks even while the node's executor is busy (here: not
    spinning at all), and stop() wakes it at once."""
    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("ticker_alone", context=context, parameter_overrides=[
            Parameter("use_sim_time", value=True)])
        ticks = []
        ticker = ClockTicker(node, PERIOD_NS, ticks.append, on_error=pytest.fail)
        clock = node.create_publisher(Clock, "/clock", 10)
        wait_until(lambda: clock.get_subscription_count() >= 2, 10, "the /clock readers")
        for k, now in enumerate([12_500_000, 20_833_333, 33_333_333], start=1):
            clock.publish(Clock(clock=Time(sec=0, nanosec=now)))
            wait_until(lambda: len(ticks) == k, 10, f"the tick at {now}")
        assert ticks == [12_500_000, 20_833_333, 33_333_333]
        assert node.get_clock().now().nanoseconds == 0   # nobody ran the time source
        ticker.stop()
        assert node.count_subscribers("/clock") == 1     # the time source's, not the ticker's
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_a_clock_that_jumps_back_restarts_the_grid_and_says_so(ticking):
    """A simulator restarted from t = 0 under a running node: the ticker ticks on the new
    grid at once (an old grid point 35 s ahead would wait forever) and reports the jump."""
    publish, ticks, jumps = ticking
    publish(35_312_500_000)
    wait_until(lambda: ticks, 10, "a tick at 35.3 s")
    publish(0)
    wait_until(lambda: jumps, 10, "the jump report")
    assert jumps == [(35_312_500_000, 0)]
    publish(12_500_000)
    wait_until(lambda: len(ticks) == 2, 10, "the first tick of the new grid")
    assert ticks == [35_312_500_000, 12_500_000]


def test_a_tick_is_sent_again_while_the_clock_waits_for_it(ticking):
    """A lock-step simulator holds its clock at the tick time until the tick's message
    arrives, republishing /clock; if that message was lost (published before discovery
    matched), the tick runs again with the same time after RESEND_AFTER wall seconds."""
    import time
    from mt_robot.ros.clock_ticker import RESEND_AFTER
    publish, ticks, _ = ticking
    publish(12_500_000)
    wait_until(lambda: ticks == [12_500_000], 10, "the first tick")
    began = time.monotonic()
    while len(ticks) < 2 and time.monotonic() - began < 10 * RESEND_AFTER:
        publish(12_500_000)     # the simulator's repeats of the standing clock
        time.sleep(0.05)
    assert ticks == [12_500_000, 12_500_000]
    assert time.monotonic() - began >= RESEND_AFTER * 0.9
    publish(20_833_333)
    wait_until(lambda: len(ticks) == 3, 10, "the next grid tick")
    assert ticks[-1] == 20_833_333
    quiet_until = time.monotonic() + 2 * RESEND_AFTER   # a silent clock (no simulator)
    while time.monotonic() < quiet_until:
        assert len(ticks) == 3                          # nothing is sent again
        time.sleep(0.05)
