"""Every dependency key of package.xml resolves on ROS 2 Jazzy / Ubuntu noble, checked
against the rosdep snapshot in ../shared/rosdep (rule files and the Jazzy distribution
file; see its README), so ``rosdep install --from-paths src`` works on a real install."""
from pathlib import Path

import pytest
import yaml
from catkin_pkg.package import parse_package

REPO = Path(__file__).resolve().parents[2]
SNAPSHOT = REPO.parent / "shared" / "rosdep"
DISTRO, PLATFORM, CODENAME = "jazzy", "ubuntu", "noble"
#: rosdep's installer keys: a platform rule keyed by one of these applies to every version.
INSTALLERS = {"apt", "pip", "source", "gem", "npm"}


def dependency_keys() -> list[str]:
    """Every rosdep key package.xml names, of every dependency kind, once."""
    package = parse_package(REPO / "package.xml")
    groups = (package.build_depends, package.buildtool_depends, package.build_export_depends,
              package.exec_depends, package.test_depends, package.doc_depends)
    return sorted({dependency.name for group in groups for dependency in group})


def has_platform_rule(entry, platform: str = PLATFORM, codename: str = CODENAME) -> bool:
    """Whether a rule-file entry installs something (or nothing, by design) on
    ``platform`` ``codename``: a list or an installer mapping for the whole platform, or a
    rule for that codename (``'*'`` when the codename has none; null means unavailable)."""
    if not isinstance(entry, dict) or entry.get(platform) is None:
        return False
    rule = entry[platform]
    if isinstance(rule, list) or set(rule) & INSTALLERS:
        return True
    return (rule[codename] if codename in rule else rule.get("*")) is not None


def released_packages(distribution: dict) -> set[str]:
    """Package names released in a distribution file (REP 143): a repository's release
    ``packages``, or the repository's own name when it lists none."""
    names = set()
    for name, repository in distribution["repositories"].items():
        release = repository.get("release")
        if release and release.get("version"):
            names.update(release.get("packages") or [name])
    return names


@pytest.fixture(scope="module")
def resolvable() -> set[str]:
    if not SNAPSHOT.is_dir():
        pytest.skip(f"no rosdep snapshot at {SNAPSHOT} (a copy of shared/ beside the "
                    "repository provides it)")
    keys = set()
    for rules in ("base.yaml", "python.yaml"):
        entries = yaml.safe_load((SNAPSHOT / rules).read_text())
        keys.update(key for key, entry in entries.items() if has_platform_rule(entry))
    distribution = yaml.safe_load((SNAPSHOT / f"{DISTRO}-distribution.yaml").read_text())
    return keys | released_packages(distribution)


def test_every_package_xml_key_resolves(resolvable):
    unresolved = [key for key in dependency_keys() if key not in resolvable]
    assert not unresolved, (f"package.xml keys rosdep cannot resolve for {DISTRO} on "
                            f"{PLATFORM} {CODENAME}: {unresolved}")


def test_launch_files_have_their_dependencies():
    assert {"launch", "launch_ros"} <= set(dependency_keys())


@pytest.mark.parametrize("entry, expected", [
    ({"ubuntu": ["python3-can"]}, True),
    ({"ubuntu": {"pip": {"packages": ["pybullet"]}}}, True),
    ({"ubuntu": {"*": ["python3-tqdm"]}}, True),
    ({"ubuntu": {"noble": ["x"], "focal": None}}, True),
    ({"ubuntu": {"*": ["x"], "noble": None}}, False),
    ({"ubuntu": {"focal": ["x"]}}, False),
    ({"debian": ["x"]}, False),
    ({"ubuntu": None}, False),
])
def test_platform_rules(entry, expected):
    assert has_platform_rule(entry) is expected


def test_released_packages():
    distribution = {"repositories": {
        "common_interfaces": {"release": {"packages": ["std_msgs", "sensor_msgs"],
                                          "version": "5.3.5-1"}},
        "rclpy": {"release": {"version": "7.1.4-1"}},
        "unreleased": {"source": {"type": "git"}},
        "no_version": {"release": {"packages": ["ghost"]}}}}
    assert released_packages(distribution) == {"std_msgs", "sensor_msgs", "rclpy"}


#: The rosdep key of package.xml that installs each third-party module the package imports
#: (mcap's own dependencies come with mcap-ros2-support; Ray is an optional extra of
#: ``experiment run --executor ray``, not a dependency).
IMPORT_KEYS = {
    "ament_index_python": "ament_index_python", "can": "python3-can",
    "diagnostic_msgs": "diagnostic_msgs", "lz4": "mcap-ros2-support",
    "matplotlib": "python3-matplotlib", "mcap": "mcap-ros2-support", "nav_msgs": "nav_msgs",
    "numpy": "python3-numpy", "pybullet": "python3-pybullet-pip", "ray": None,
    "rcl_interfaces": "rcl_interfaces", "rclpy": "rclpy", "rosbags": "python3-rosbags-pip",
    "rosgraph_msgs": "rosgraph_msgs", "scipy": "python3-scipy", "sensor_msgs": "sensor_msgs",
    "std_msgs": "std_msgs", "std_srvs": "std_srvs", "tqdm": "python3-tqdm",
    "yaml": "python3-yaml", "zstandard": "mcap-ros2-support",
}


def imported_modules() -> set[str]:
    """The top-level third-party modules the package's code imports."""
    import ast
    import sys
    own = {"mt_robot", "mt_gait", "mt_sim_bridge"}
    names = set()
    for package in own:
        for path in (REPO / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Import):
                    names.update(alias.name.split(".")[0] for alias in node.names)
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names.add(node.module.split(".")[0])
    return names - own - set(sys.stdlib_module_names)


def test_every_module_the_package_imports_is_a_dependency():
    """`matter-transport analyze` imports rosbags, which package.xml did not name: a
    `rosdep install` left analyze failing with an ImportError."""
    unknown = sorted(imported_modules() - set(IMPORT_KEYS))
    assert not unknown, f"add {unknown} to IMPORT_KEYS and package.xml"
    keys = set(dependency_keys())
    missing = {module: key for module, key in IMPORT_KEYS.items()
               if key is not None and key not in keys}
    assert not missing, f"package.xml lacks the keys of {missing}"
