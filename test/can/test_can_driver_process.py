"""can_driver_node as a process of its own, started as ``ros2 run`` starts it, checked over
DDS by an independent node: the E-stop is answered while a handshake holds the executor."""
import time
import uuid

import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from std_srvs.srv import Trigger

from test_support.processes import NodeProcess
from test_support.ros import SpinningNode, wait_until

pytestmark = pytest.mark.ros  # starts processes or DDS participants

#: Long beside an E-stop's round trip over DDS on a loaded machine (well under 0.1 s).
PROBE_TIMEOUT = 8.0


def test_estop_is_answered_while_configure_waits_for_the_actuators(ros_node):
    """No actuator is on the (virtual) bus, so configure opens it and then probes for the
    whole probe_timeout in the executor's thread. An E-stop meanwhile must be answered at
    once, with the bus open: its frames sent, while configure is still waiting."""
    with NodeProcess("can_driver_node", "--ros-args", "-p", "n_modules:=2",
                     "-p", "buses.can0.interface:=virtual",
                     "-p", f"buses.can0.channel:=estop-{uuid.uuid4().hex}",
                     "-p", f"probe_timeout:={PROBE_TIMEOUT}") as driver:
        unconfigured = ros_node.call(Trigger, "/can_driver_node/estop", Trigger.Request())
        assert "reached no actuator" in unconfigured.message, driver.output()
        configure = call_async(ros_node, ChangeState, "/can_driver_node/change_state",
                               ChangeState.Request(transition=Transition(
                                   id=Transition.TRANSITION_CONFIGURE)))
        sent_at = time.monotonic()
        replies = []   # (seconds the E-stop took, its message, configure done then)
        while time.monotonic() - sent_at < PROBE_TIMEOUT and not configure.done():
            called = time.monotonic()
            message = ros_node.call(Trigger, "/can_driver_node/estop", Trigger.Request(),
                                    timeout=2 * PROBE_TIMEOUT).message
            replies.append((time.monotonic() - called, message, configure.done()))
            if "sent to all 6 actuators" in message:
                break
            time.sleep(0.1)
        took, message, configure_done = replies[-1]
        assert "sent to all 6 actuators" in message and not configure_done, \
            (replies, driver.output())
        assert took < PROBE_TIMEOUT / 4, replies
        wait_until(configure.done, 2 * PROBE_TIMEOUT, "configure's response")
        assert not configure.result().success   # nobody answered the probe


def call_async(ros_node: SpinningNode, srv_type, name: str, request):
    """Send ``request`` once the service is matched; its future."""
    client = ros_node.node.create_client(srv_type, name)
    assert client.wait_for_service(timeout_sec=20.0), f"service {name}"
    time.sleep(SpinningNode.SETTLE)
    return client.call_async(request)


def test_sigterm_during_a_handshake_ends_the_node_at_once(ros_node):
    """SIGTERM while configure probes for actuators that are not there: the node ends in
    about the time a stop takes, not probe_timeout later (7.7 s of an 8 s probe before; a
    supervisor such as ros2 launch may SIGKILL it first, leaving no time for exit frames).
    The longest probe, so that a loaded machine has time to start it."""
    import signal
    probe = 10.0   # the longest probe_timeout allowed
    with NodeProcess("can_driver_node", "--ros-args", "-p", "n_modules:=2",
                     "-p", "buses.can0.interface:=virtual",
                     "-p", f"buses.can0.channel:=term-{uuid.uuid4().hex}",
                     "-p", f"probe_timeout:={probe}") as driver:
        configure = call_async(ros_node, ChangeState, "/can_driver_node/change_state",
                               ChangeState.Request(transition=Transition(
                                   id=Transition.TRANSITION_CONFIGURE)))
        wait_until(lambda: "sent to all 6 actuators" in ros_node.call(
            Trigger, "/can_driver_node/estop", Trigger.Request(), timeout=probe).message,
                   probe / 2, "configure to open the bus and probe")
        assert not configure.done()
        stopped = time.monotonic()
        driver.process.send_signal(signal.SIGTERM)
        assert driver.wait(timeout=2 * probe) == 0, driver.output()
        assert time.monotonic() - stopped < probe / 4, driver.output()
