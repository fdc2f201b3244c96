"""A periodic callback on a node's clock, run from its own thread.

rclpy's Python executor spends several hundred microseconds of CPU per timer callback on
this class of machine, more than a whole gait tick, so a node that must tick fast (the gait
at 500 Hz) runs its tick in a :class:`ClockTicker` instead, and leaves the executor to its
services and parameters. The ticker keeps rcl timers' semantics:

* ticks fall on the grid ``k * period`` of the node's clock, so with ``use_sim_time`` a
  node ticks at the same sim times whatever the load (the bridge's lock-step relies on it);
  the first tick is the first grid point after the ticker was created, as an rcl timer's;
* a late tick runs as soon as possible (at the clock's time then) and missed ticks are
  skipped, never bunched;
* on sim time it wakes on every ``/clock`` message, on system time it sleeps until the
  next grid point;
* on sim time, when ``/clock`` keeps arriving with the time of the last tick for
  :data:`RESEND_AFTER` wall seconds, that tick runs again with the same time: a lock-step
  simulator republishes its clock while it waits for the tick's message, and the first
  one may have been published before discovery had matched it;
* when the clock goes backwards (a simulator restarted from sim time 0 under a running
  node, or a system clock stepped back) the grid starts again from the new time, as at
  creation, and on sim time ``on_jump(old_ns, new_ns)`` is told before the next tick:
  without it the ticker would wait for the old grid point, and a lock-step simulator for
  its command, forever.

On sim time the ticker takes ``/clock`` itself, from a subscription of its own that it waits
on in its thread (:mod:`mt_robot.ros.direct_take`). Through the node's
executor and a clock jump callback, the command for a ``/clock`` message went out 0.81 ms
after the message (median round trip), and a lock-step simulator waits for that at every
command; this way it is 0.48 ms. The node's clock is still set by its time source; the
ticker ticks at the newer of the two times.

On system time the loop reads ``time.time_ns()`` (what the ROS clock reads when no sim time
is active) and sleeps with ``time.sleep``: an rclpy ``Clock.now()`` and an ``Event.wait`` with
a timeout cost about 50 us of CPU per tick between them, a third of a gait tick.
"""
from __future__ import annotations

import threading
import time
from typing import Callable

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from mt_robot.ros.direct_take import MessageWaiter, TakenByOwner, no_callback, take_serialized
from mt_robot.ros.wire import ClockFrame

#: Longest wait between two looks at the clock (s): bounds the reaction to a shutdown.
MAX_WAIT = 0.1
#: Wall seconds sim time may stand still at the last tick before that tick is sent again:
#: a lock-step simulator holds its clock there until the tick's message arrives, and a
#: message published before the publisher matched the simulator's subscription is lost.
RESEND_AFTER = 0.5


class ClockTicker:
    """Calls ``tick(now_ns)`` every ``period_ns`` nanoseconds of ``node``'s clock until
    stopped; ``now_ns`` is the clock's time at the tick in integer nanoseconds (read once:
    a tick need not read the clock again)."""

    def __init__(self, node: Node, period_ns: int, tick: Callable[[int], None],
                 on_error: Callable[[BaseException], None],
                 on_jump: Callable[[int, int], None] | None = None):
        self._node = node
        self._clock = node.get_clock()
        self._context = node.context
        self._period = period_ns
        self._tick = tick
        self._on_error = on_error
        self._on_jump = on_jump
        self._stopped = threading.Event()
        # /clock as rclpy's time source subscribes it: best effort, the newest only
        self._clock_sub = node.create_subscription(
            Clock, "/clock", no_callback, QoSProfile(depth=1,
                                                     reliability=ReliabilityPolicy.BEST_EFFORT),
            callback_group=TakenByOwner(), raw=True)
        self._waiter = MessageWaiter(node, self._clock_sub)
        self._sim_ns = 0   # the time of the last /clock message taken
        self._clock_messages = 0   # /clock messages taken so far
        created = self._clock.now().nanoseconds
        # The grid starts at creation: looking first at a later clock (the first /clock of a
        # lock-step simulator may already be past the first grid point) must not skip it.
        self._first_tick = created - created % period_ns + period_ns
        self._thread = threading.Thread(target=self._run, name="clock_ticker", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_tick = self._first_tick
        last = None   # the clock's time at the previous look
        ticked = (None, 0.0, 0)   # clock time, wall (monotonic) time, /clock messages taken
        while not self._stopped.is_set() and self._context.ok():
            sim_time = self._clock.ros_time_is_active
            now = self._sim_now() if sim_time else time.time_ns()
            if last is not None and now < last:   # the clock went backwards
                next_tick = now - now % self._period + self._period
                if sim_time and self._on_jump is not None:   # not for a system clock step
                    self._on_jump(last, now)
            last = now
            if now - next_tick >= self._period:  # more than a period late: skip missed ticks
                next_tick = now - now % self._period
            # a simulator still republishing its clock at the last tick is waiting for it
            resend = sim_time and now == ticked[0] and self._clock_messages > ticked[2] \
                and time.monotonic() - ticked[1] >= RESEND_AFTER
            if now < next_tick and not resend:
                if sim_time:
                    self._waiter.wait(MAX_WAIT)   # until the next /clock message
                else:
                    time.sleep(min((next_tick - now) * 1e-9, MAX_WAIT))
                continue
            try:
                self._tick(now)
            except Exception as err:  # noqa: BLE001 - reported, and the ticker ends
                if self._context.ok():
                    self._on_error(err)
                return
            ticked = (now, time.monotonic(), self._clock_messages)
            if not resend:
                next_tick += self._period

    def _sim_now(self) -> int:
        """The sim time: the last /clock message's or the node clock's, if later (after a
        jump back, the node clock follows the new /clock within a spin)."""
        while (data := take_serialized(self._clock_sub)) is not None:
            try:
                self._sim_ns = ClockFrame.unpack(data)   # in order: best effort, depth 1
                self._clock_messages += 1
            except ValueError:
                pass   # a malformed message: the next one brings the time
        return max(self._sim_ns, self._clock.now().nanoseconds)

    def stop(self) -> None:
        """End the thread (after the tick in progress, or within ``MAX_WAIT``) and release
        the clock subscription."""
        self._stopped.set()
        self._waiter.wake()
        self._thread.join()
        self._node.destroy_subscription(self._clock_sub)
        self._waiter.destroy()
