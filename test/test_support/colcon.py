"""A colcon build of the package in a fresh workspace, and the environment that
``source install/setup.bash`` would give its executables and ``ros2``."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
COLCON = Path(sys.executable).parent / "colcon"
ROS2 = Path(sys.executable).parent / "ros2"


@pytest.fixture(scope="module")
def install(tmp_path_factory) -> Path:
    """colcon build of a copy of the tracked sources in a fresh workspace; the package's
    install prefix (``install/matter_transport``)."""
    workspace = tmp_path_factory.mktemp("ws")
    source = workspace / "src" / "matter_transport"
    tracked = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO,
                             check=True, capture_output=True, text=True).stdout.split()
    for name in tracked:
        if (REPO / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, source / name)
    listed = subprocess.run([str(COLCON), "list", "--base-paths", "src"], cwd=workspace,
                            capture_output=True, text=True, check=True).stdout
    assert "(ros.ament_python)" in listed, listed
    build = subprocess.run([str(COLCON), "build", "--base-paths", "src"], cwd=workspace,
                           capture_output=True, text=True)
    assert build.returncode == 0, build.stdout + build.stderr
    return workspace / "install" / "matter_transport"


def install_env(prefix: Path) -> dict[str, str]:
    """What ``source install/setup.bash`` would set for this package: its site-packages
    first, and the ament index of the install prefix and of the virtual environment."""
    site = next(prefix.glob("lib/python3*/site-packages"))
    return {"PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]),
            "AMENT_PREFIX_PATH": os.pathsep.join([str(prefix), sys.prefix])}


def require_ros2() -> None:
    """Skip the calling test module unless the ``ros2`` command line and ``ros2 launch``
    are installed in the virtual environment."""
    try:
        import launch_ros  # noqa: F401
        import ros2launch  # noqa: F401
    except ImportError:
        launch_ros = None
    if not ROS2.exists() or launch_ros is None:
        pytest.skip("ros2 / ros2 launch are not installed in this virtual environment "
                    "(they are not on PyPI: `make venv` installs them from "
                    "../shared/ros-tools where that folder exists)", allow_module_level=True)
