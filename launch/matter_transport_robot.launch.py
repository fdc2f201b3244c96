"""``ros2 launch matter_transport matter_transport_robot.launch.py`` on the real robot.

Starts the gait node and the CAN driver with the stack's params file. Nothing moves until
the operator says so: the CAN driver is a managed node that opens no bus before
``ros2 lifecycle set /can_driver_node configure`` (then ``activate``), and the gait waits for
``ros2 service call /gait_node/start std_srvs/srv/Trigger`` whatever the params file's
``autostart`` says. Without CAN hardware the nodes start and configure fails naming the bus;
point the driver at other buses with a params file of your own (``params_file:=``, its
``buses.<bus>`` blocks: docs/can.md). ``ros2 launch ... --show-args`` lists the arguments.

Every override here is given with the node's name and namespace (``namespace=""``), so
launch_ros writes it under that node's own key: an override written under ``/**`` would lose
to the params file's node section.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, Shutdown
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, NotEqualsSubstitution
from launch_ros.actions import LifecycleNode, Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description():
    share = get_package_share_directory("matter_transport")
    params = LaunchConfiguration("params_file")
    record = LaunchConfiguration("record")
    return LaunchDescription([
        DeclareLaunchArgument(
            "params_file",
            default_value=os.path.join(share, "config", "matter_transport.yaml"),
            description="the stack's params file (robot, gait, CAN buses, recorder)"),
        DeclareLaunchArgument(
            "record", default_value="",
            description="bag folder to record every topic to (must not exist); "
                        "empty: no recorder"),
        Node(package="matter_transport", executable="recorder_node", name="recorder_node",
             namespace="",
             parameters=[params, {"output": ParameterValue(record, value_type=str)}],
             condition=IfCondition(NotEqualsSubstitution(record, "")),
             # a recorder that ends (refusing its folder, say) ends the launch: nothing
             # runs unrecorded that was meant to be recorded
             on_exit=Shutdown(reason="the recorder ended")),
        LifecycleNode(package="matter_transport", executable="can_driver_node",
                      name="can_driver_node", namespace="",
                      parameters=[params, {"autostart": False}], output="screen"),
        Node(package="matter_transport", executable="gait_node", name="gait_node",
             namespace="", parameters=[params, {"autostart": False}], output="screen"),
    ])
