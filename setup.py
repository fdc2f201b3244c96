"""ament_python package definition of matter_transport.

colcon builds it on a ROS 2 Jazzy install (executables land in lib/matter_transport, so
``ros2 run matter_transport <node>`` finds them); ``pip install -e .`` installs the same entry
points into a virtual environment for the PyPI-based set-up described in README.md.
"""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "matter_transport"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["mt_robot*", "mt_gait*", "mt_sim_bridge*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    package_data={"mt_sim_bridge.experiment": ["specs/*.yaml"]},
    install_requires=["setuptools"],
    extras_require={"ray": ["ray"]},   # `experiment run --executor ray`; pinned in requirements.txt
    zip_safe=True,
    maintainer="matter_transport developers",
    maintainer_email="maintainers@matter-transport.example.com",
    description="Open-loop ROS 2 control stack for multi-legged matter transport on rugose terrain",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "gait_node = mt_gait.gait_node:main",
            "sim_bridge_node = mt_sim_bridge.standins.bridge_node:main",
            "can_driver_node = mt_robot.can.driver_node:main",
            "recorder_node = mt_robot.bag.recorder_node:main",
            "actuator_emulator = mt_sim_bridge.standins.emulator_cli:main",
            "matter-transport = mt_robot.tools.cli:main",
        ],
    },
)
