"""``ros2 launch matter_transport matter_transport_sim.launch.py`` on a full ROS 2 install.

Starts the same nodes as ``matter-transport bringup --sim [--record DIR]`` with the stack's
params file, on sim time; the gait starts by itself. ``max_sim_time:=T`` makes it one trial:
the bridge ends at sim time T, and when the bridge ends the whole launch does.
``ros2 launch ... --show-args`` lists the arguments.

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
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description():
    share = get_package_share_directory("matter_transport")
    params = LaunchConfiguration("params_file")
    record = LaunchConfiguration("record")
    max_sim_time = LaunchConfiguration("max_sim_time")
    sim_time = {"use_sim_time": True}
    return LaunchDescription([
        DeclareLaunchArgument(
            "params_file",
            default_value=os.path.join(share, "config", "matter_transport.yaml"),
            description="the stack's params file (robot, gait, simulator, recorder)"),
        DeclareLaunchArgument(
            "record", default_value="",
            description="bag folder to record every topic to (must not exist); "
                        "empty: no recorder"),
        DeclareLaunchArgument(
            "max_sim_time", default_value="0.0",
            description="sim time in s at which the trial ends and the launch with it; "
                        "0: run until Ctrl-C"),
        Node(package="matter_transport", executable="recorder_node", name="recorder_node",
             namespace="",
             parameters=[params, {**sim_time,
                                  "output": ParameterValue(record, value_type=str)}],
             condition=IfCondition(NotEqualsSubstitution(record, "")),
             # a recorder that ends (refusing its folder, say) ends the launch: nothing
             # runs unrecorded that was meant to be recorded
             on_exit=Shutdown(reason="the recorder ended")),
        # the clock source: the bridge itself runs on system time (use_sim_time false)
        Node(package="matter_transport", executable="sim_bridge_node",
             name="sim_bridge_node", namespace="",
             parameters=[params, {"max_sim_time":
                                  ParameterValue(max_sim_time, value_type=float)}],
             output="screen", on_exit=Shutdown(reason="the simulation ended")),
        Node(package="matter_transport", executable="gait_node", name="gait_node",
             namespace="", parameters=[params, sim_time], output="screen"),
    ])
