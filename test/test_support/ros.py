"""An independent rclpy observer for end-to-end tests, with deadline-based waits."""
from __future__ import annotations

import contextlib
import threading
import time
from typing import Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile

from mt_robot.ros.qos import LATCHED  # noqa: F401 (re-exported: the tests subscribe with it)


def wait_until(predicate: Callable[[], bool], timeout: float, what: str,
               poll: float = 0.02) -> None:
    """Poll ``predicate`` until it holds; fail with ``what`` after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll)


class SpinningNode:
    """A node in a private context, spun by a background executor thread.

    ``collect(topic, type)`` subscribes and returns a list that fills with
    ``(receive_monotonic_time, msg)`` tuples.
    """

    SETTLE = 0.5         # s after a service appears before a one-shot request is sent
    RESEND_PERIOD = 2.0  # s without an answer before an idempotent request is sent again

    def __init__(self, name: str):
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self._clients: dict = {}  # service name -> its client, matched once and reused
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # the context was shut down under the executor
            pass

    def collect(self, topic: str, msg_type, qos: QoSProfile | int = 100) -> list:
        received: list = []
        self.node.create_subscription(
            msg_type, topic, lambda msg: received.append((time.monotonic(), msg)), qos)
        return received

    def wait_for_publisher(self, topic: str, timeout: float = 20.0) -> None:
        wait_until(lambda: self.node.count_publishers(topic) > 0, timeout,
                   f"a publisher on {topic}")

    def call(self, srv_type, name: str, request, timeout: float = 20.0,
             idempotent: bool = False):
        """Call a service once it is available and return the response.

        ``wait_for_service`` only sees this side of discovery: the server's response writer
        may not have matched our response reader yet, and Fast DDS drops a response it
        cannot deliver within 100 ms. So an ``idempotent`` request is sent again every
        ``RESEND_PERIOD`` until it is answered; any other request waits ``SETTLE`` after the
        service appears, the time discovery takes to finish on a loaded machine.
        """
        client = self._clients.get(name)
        new = client is None
        if new:
            client = self._clients[name] = self.node.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise AssertionError(f"service {name} not available within {timeout} s")
        if new and not idempotent:
            time.sleep(self.SETTLE)
        deadline = time.monotonic() + timeout
        while True:
            future = client.call_async(request)
            patience = self.RESEND_PERIOD if idempotent else timeout
            try:
                wait_until(future.done, min(patience, deadline - time.monotonic()),
                           f"the response of {name}")
                return future.result()
            except AssertionError:
                client.remove_pending_request(future)
                if time.monotonic() >= deadline:
                    raise AssertionError(
                        f"timed out after {timeout} s waiting for the response of {name}")

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        if self.context.ok():
            rclpy.shutdown(context=self.context)
        self._thread.join(timeout=2.0)


@contextlib.contextmanager
def node_in_process(node_class, **parameters):
    """A ``node_class`` node in a private context of this process, not spun (the test calls
    what its executor and clock would), with ``parameters`` overridden."""
    from rclpy.parameter import Parameter
    context = Context()
    rclpy.init(context=context)
    node = node_class(context=context, parameter_overrides=[
        Parameter(name, value=value) for name, value in parameters.items()])
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
