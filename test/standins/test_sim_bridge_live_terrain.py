"""sim_bridge_node: a live terrain_file is read when it is set, so one that cannot be read
is refused by the parameter change itself, not by every later ``~/reset``."""
import signal

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from std_msgs.msg import String
from std_srvs.srv import Trigger

from test_support.processes import NodeProcess
from test_support.ros import LATCHED, wait_until

pytestmark = pytest.mark.ros


def set_terrain_file(observer, path: str):
    request = SetParameters.Request(parameters=[Parameter(
        name="terrain_file", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                  string_value=path))])
    return observer.call(SetParameters, "/sim_bridge_node/set_parameters", request,
                         idempotent=True).results[0]


def test_an_unreadable_live_terrain_file_is_refused_and_the_reset_still_works(ros_node):
    """It used to be accepted ("Set parameter successful"), and every reset after it was
    refused until someone cleared terrain_file."""
    settings = ros_node.collect("sim_settings", String, LATCHED)
    with NodeProcess("sim_bridge_node", "--ros-args", "-p", "n_modules:=3",
                     "-p", "pacing:=realtime", "-p", "wait_for_commander:=false") as bridge:
        wait_until(lambda: settings, 30, "the first sim_settings")
        result = set_terrain_file(ros_node, "/nonexistent.json")
        assert not result.successful
        assert result.reason == ("refused: terrain_file: cannot read /nonexistent.json: "
                                 "No such file or directory")
        values = ros_node.call(GetParameters, "/sim_bridge_node/get_parameters",
                               GetParameters.Request(names=["terrain_file"]),
                               idempotent=True).values
        assert values[0].string_value == ""                       # the old value stays
        seen = len(settings)
        response = ros_node.call(Trigger, "/sim_bridge_node/reset", Trigger.Request())
        assert response.success and response.message.startswith("world reset at t = "), \
            response.message
        wait_until(lambda: len(settings) > seen, 10, "sim_settings after the reset")
        assert bridge.stop(signal.SIGINT) == 0, bridge.output()
