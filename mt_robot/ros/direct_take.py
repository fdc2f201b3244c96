"""Subscriptions that a thread of the node takes from itself, not through the executor.

rclpy's Python executor spends a few hundred microseconds of CPU per message on this class
of machine (it rebuilds its wait set and runs a coroutine per callback), as much as a light
robot's physics step. The two hot paths of the stack therefore take their messages
themselves: the bridge's physics loop its ``joint_commands`` and gait_node's tick thread
its ``/clock``. Such a subscription is created with ``callback_group=TakenByOwner()`` (no
executor runs it, its callback is :func:`no_callback`), its owner takes messages with
:func:`take_serialized` and blocks until one arrives with a :class:`MessageWaiter`, an rcl
wait set as ``rclpy.wait_for_message`` uses.

A service can be served the same way, by a :class:`ServiceThread` of its own, when it must
not wait for the executor: the driver's E-stop is answered while a lifecycle transition or
an E-stop reset waits up to ``probe_timeout`` in a handshake in the executor's thread. (A
MultiThreadedExecutor would do that too, but it cost the driver's 150 Hz cycle a third of
its rate: 97-125 Hz with 150-320 skipped cycles in 6 s, against 146-150 Hz and 0-25
single-threaded, with 30 actuators, ``bench can``'s node set-up.)
"""
from __future__ import annotations

import threading
import traceback

from rclpy.callback_groups import CallbackGroup
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.service import Service
from rclpy.subscription import Subscription


class TakenByOwner(CallbackGroup):
    """A callback group no executor runs: the subscription's owner takes the messages."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


def no_callback(_msg) -> None:
    """The callback of a subscription its owner takes from (never called)."""


def take_serialized(subscription: Subscription) -> bytes | None:
    """The next message of ``subscription`` as serialized CDR, or None if none is waiting."""
    with subscription.handle:
        taken = subscription.handle.take_message(subscription.msg_type, True)
    return None if taken is None else taken[0]


class MessageWaiter:
    """Blocks one thread until ``subscription`` has a message, :meth:`wake` is called from
    another thread, or a timeout passes. Use it from one thread only."""

    def __init__(self, node: Node, subscription: Subscription):
        self._subscription = subscription
        self._wake = GuardCondition(None, None, context=node.context)
        self._wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, node.context.handle)

    def wait(self, timeout: float) -> None:
        """Return when a message is waiting (at once if one already is), after
        :meth:`wake`, or after ``timeout`` seconds."""
        with self._subscription.handle, self._wake.handle:
            self._wait_set.clear_entities()
            self._wait_set.add_subscription(self._subscription.handle)
            self._wait_set.add_guard_condition(self._wake.handle)
            self._wait_set.wait(max(0, round(timeout * 1e9)))

    def wake(self) -> None:
        """End the current (or the next) :meth:`wait` now; safe from any thread."""
        self._wake.trigger()

    def destroy(self) -> None:
        self._wake.destroy()


class ServiceThread:
    """Serves ``service`` (created with ``callback_group=TakenByOwner()``) from a thread of
    its own: each request is taken and answered as it arrives, whatever the executor is
    doing, and until :meth:`stop`, even after the context has shut down (a node stopped by
    SIGTERM in the middle of a handshake still answers its E-stop while it winds down).
    :meth:`stop` before the node is destroyed."""

    def __init__(self, node: Node, service: Service):
        self._node = node
        self._service = service
        self._wake = GuardCondition(None, None, context=node.context)
        self._wait_set = _rclpy.WaitSet(0, 1, 0, 0, 1, 0, node.context.handle)
        self._stopping = False
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name=f"service {service.service_name}")

    def start(self) -> "ServiceThread":
        self._thread.start()
        return self

    def stop(self) -> None:
        """End the thread (a request being answered is answered first); once is enough,
        and a thread never started is only let go."""
        if self._stopping:
            return
        self._stopping = True
        self._wake.trigger()
        if self._thread.is_alive():
            self._thread.join()
        self._wake.destroy()

    def _run(self) -> None:
        while not self._stopping:
            with self._service.handle, self._wake.handle:
                self._wait_set.clear_entities()
                self._wait_set.add_service(self._service.handle)
                self._wait_set.add_guard_condition(self._wake.handle)
                self._wait_set.wait(-1)   # until a request or stop()
            while not self._stopping and self._serve_one():
                pass

    def _serve_one(self) -> bool:
        """Answer one waiting request; False if none was waiting."""
        service = self._service
        with service.handle:
            request, header = service.handle.service_take_request(service.srv_type.Request)
        if header is None:
            return False
        try:
            response = service.callback(request, service.srv_type.Response())
        except Exception:   # the service must outlive one failed request: logged, unanswered
            self._node.get_logger().error(
                f"{service.service_name}: request failed\n{traceback.format_exc()}")
            return True
        service.send_response(response, header)
        return True
