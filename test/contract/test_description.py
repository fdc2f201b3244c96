"""Robot description: names, counts, actuators, validation messages and the URDF."""
import xml.etree.ElementTree as ET

import pytest
import yaml

from mt_robot.contract.description import load_robot
from mt_robot.contract.motors import load_motor_table
from mt_robot.contract.paramfile import ConfigError, SettingError
from mt_robot.contract.paths import config_file


@pytest.mark.parametrize("n", [1, 3, 8, 16])
def test_joint_and_leg_counts(n):
    robot = load_robot(n)
    assert len(robot.joint_names) == 4 * n - 2
    assert len(robot.leg_names) == 2 * n
    assert len(robot.yaw_joint_names) == len(robot.pitch_joint_names) == n - 1
    assert robot.leg_names[:2] == ["leg_0_left", "leg_0_right"]
    assert robot.lift_joint_names == [f"{leg}_lift" for leg in robot.leg_names]
    assert len(set(robot.joint_names)) == len(robot.joint_names)


def test_description_order_interleaves_modules():
    assert load_robot(2).joint_names == [
        "leg_0_left_lift", "leg_0_right_lift", "body_0_yaw", "body_0_pitch",
        "leg_1_left_lift", "leg_1_right_lift"]


def test_actuators_come_from_the_config():
    robot = load_robot(3)
    lift, yaw = robot.joint("leg_0_left_lift"), robot.joint("body_0_yaw")
    pitch = robot.joint("body_1_pitch")
    assert lift.actuator.motor.name == "AK60-6" and lift.effort == 15.0
    assert yaw.actuator.motor.name == "AK70-10" and yaw.effort == 25.0
    assert pitch.kind == "pitch" and pitch.actuator.motor.name == "AK70-10"
    assert (pitch.lower, pitch.upper) == (-0.6, 0.6)
    ids = [(j.actuator.bus, j.actuator.motor_id) for j in robot.joints]
    assert ids == [("can0", k) for k in range(1, 11)]


def test_sixteen_modules_fit_on_one_bus():
    robot = load_robot(16)
    assert [j.actuator.motor_id for j in robot.joints] == list(range(1, 63))


def _write_robot(tmp_path, edit):
    document = yaml.safe_load(config_file("robot.yaml").read_text())
    edit(document["/**"]["ros__parameters"]["robot"])
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


def test_joints_split_over_buses(tmp_path):
    def edit(robot):
        robot["actuators"].update(buses=["can0", "can1", "can2", "can3"], joints_per_bus=8)
    robot = load_robot(8, _write_robot(tmp_path, edit))
    buses = [j.actuator.bus for j in robot.joints]
    assert buses == ["can0"] * 8 + ["can1"] * 8 + ["can2"] * 8 + ["can3"] * 6
    assert robot.joints[8].actuator.motor_id == 1


@pytest.mark.parametrize("edit, message", [
    (lambda r: r["module"].update(mass=-1.0), "robot.module.mass = -1.0 is not allowed; "
     "expected a finite number > 0"),
    (lambda r: r["module"].pop("length"), "robot.module.length: missing"),
    (lambda r: r["leg"].update(colour="red"), "robot.leg: unknown key(s) ['colour']"),
    (lambda r: r["actuators"].update(leg_motor="AK99"), "robot.actuators.leg_motor = 'AK99' "
     "is not allowed; expected one of ['AK10-9', 'AK60-6', "),
    (lambda r: r["actuators"].update(buses=[]), "robot.actuators.buses = [] is not "
     "allowed; expected a non-empty list of distinct bus names"),
    (lambda r: r["actuators"].update(joints_per_bus=4), "joints_per_bus = 4 is not "
     "allowed; expected an integer from 22 to 127 (22 joints on 1 bus(es); or add buses)"),
    (lambda r: r["body_yaw"].update(lower=0.1), "robot.body_yaw.lower = 0.1 is not "
     "allowed; expected a finite number < 0 (0 is the straight body)"),
    (lambda r: r["body_pitch"].update(upper=-0.1), "robot.body_pitch.upper = -0.1 is "
     "not allowed; expected a finite number > 0"),
    (lambda r: r["actuators"].update(pitch_motor="AK99"), "robot.actuators.pitch_motor = "
     "'AK99' is not allowed; expected one of"),
    (lambda r: r["leg"].update(sprawl=1.6), "robot.leg.sprawl = 1.6 is not allowed; "
     "expected a number in [-lift_lower (0.2), pi/2 (1.5708))"),
    (lambda r: r["leg"].update(sprawl=0.1), "robot.leg.sprawl = 0.1 is not allowed; "
     "expected a number in [-lift_lower (0.2), pi/2 (1.5708))"),
    (lambda r: r["module"].pop("bracket_mass"), "robot.module.bracket_mass: missing"),
])
def test_bad_config_names_the_key(tmp_path, edit, message):
    with pytest.raises(ConfigError) as err:
        load_robot(6, _write_robot(tmp_path, edit))
    assert message in str(err.value)


@pytest.mark.parametrize("n", [0, 17, 2.0, True])
def test_bad_module_count(n):
    with pytest.raises(ConfigError, match=r"^n_modules = .* is not allowed; expected an "
                                         r"integer from 1 to 16$"):
        load_robot(n)



@pytest.mark.parametrize("fields, name, value, allowed", [
    ({"t_max": 0}, "motors.AK60-6.t_max", 0, "a finite number > 0"),
    ({"kp_max": "high"}, "motors.AK60-6.kp_max", "high", "a finite number > 0"),
    ({"protocol": ""}, "motors.AK60-6.protocol", "", "a protocol family name such as 'mit'"),
])
def test_a_bad_motor_value_names_key_value_and_rule(tmp_path, fields, name, value, allowed):
    document = yaml.safe_load(config_file("motors.yaml").read_text())
    document["/**"]["ros__parameters"]["motors"]["AK60-6"].update(fields)
    path = tmp_path / "motors.yaml"
    path.write_text(yaml.safe_dump(document))
    with pytest.raises(SettingError) as err:
        load_motor_table(path)
    assert str(err.value) == f"{path}: {name} = {value!r} is not allowed; expected {allowed}"
    assert (err.value.value, err.value.allowed) == (value, allowed)

def test_urdf_structure():
    robot = load_robot(4)
    root = ET.fromstring(robot.to_urdf())
    joints = {j.get("name"): j for j in root.iter("joint")}
    actuated = [name for name, j in joints.items()
                if j.get("type") == "revolute" and not name.endswith("_knee")]
    assert sorted(actuated) == sorted(robot.joint_names)
    assert sorted(n for n in joints if n.endswith("_knee")) == sorted(robot.knee_joint_names)
    links = {link.get("name") for link in root.iter("link")}
    assert {"base_link", "module_0", "module_3"} | set(robot.foot_link_names) <= links
    limit = joints["leg_2_right_lift"].find("limit")
    assert float(limit.get("effort")) == 15.0 and float(limit.get("upper")) == 1.2
    pitch = joints["body_1_pitch"]
    assert pitch.find("axis").get("xyz") == "0 1 0"
    assert (pitch.find("parent").get("link"), pitch.find("child").get("link")) == \
        ("bracket_1", "module_2")


def test_urdf_root_has_no_inertia_for_kdl():
    root = ET.fromstring(load_robot(3).to_urdf())
    base = next(link for link in root.iter("link") if link.get("name") == "base_link")
    assert base.find("inertial") is None
    sim = ET.fromstring(load_robot(3).to_urdf(root_mass=1e-3))
    base = next(link for link in sim.iter("link") if link.get("name") == "base_link")
    assert float(base.find("inertial/mass").get("value")) == 1e-3


def test_urdf_loads_in_pybullet(tmp_path):
    pybullet = pytest.importorskip("pybullet")
    robot = load_robot(5)
    path = tmp_path / "robot.urdf"
    path.write_text(robot.to_urdf())
    client = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(path), physicsClientId=client)
        names = [pybullet.getJointInfo(body, k, physicsClientId=client)[1].decode()
                 for k in range(pybullet.getNumJoints(body, physicsClientId=client))]
        assert set(robot.joint_names) <= set(names)
        # modules one pitch apart along -x
        link = {pybullet.getJointInfo(body, k, physicsClientId=client)[12].decode(): k
                for k in range(len(names))}
        x = [pybullet.getLinkState(body, link[f"module_{i}"], physicsClientId=client)[0][0]
             for i in range(5)]
        assert x == pytest.approx([-0.1 * i for i in range(5)], abs=1e-6)
    finally:
        pybullet.disconnect(client)


def _pybullet_robot(tmp_path, robot):
    """The robot's simulator URDF in a fresh pybullet client, base pinned at z = 0."""
    pybullet = pytest.importorskip("pybullet")
    path = tmp_path / "robot.urdf"
    path.write_text(robot.to_urdf(root_mass=1e-3))
    client = pybullet.connect(pybullet.DIRECT)
    body = pybullet.loadURDF(str(path), useFixedBase=True, physicsClientId=client)
    infos = [pybullet.getJointInfo(body, k, physicsClientId=client)
             for k in range(pybullet.getNumJoints(body, physicsClientId=client))]
    joint = {info[1].decode(): info[0] for info in infos}
    link = {info[12].decode(): info[0] for info in infos}

    def position(name, local=(0.0, 0.0, 0.0)):
        """World position of the point ``local`` of link ``name``'s frame."""
        state = pybullet.getLinkState(body, link[name], computeForwardKinematics=True,
                                      physicsClientId=client)
        return pybullet.multiplyTransforms(state[4], state[5], local, (0, 0, 0, 1))[0]

    def set_joint(name, angle):
        pybullet.resetJointState(body, joint[name], angle, physicsClientId=client)

    return pybullet, client, position, set_joint


def test_geometry_clears_the_paper_terrain(tmp_path):
    """Forward kinematics of the URDF itself (pybullet), not the description's formulas:
    at the default lift the foot rises at least 2 R_g L = 6.4 cm (R_g = 0.32, L = 0.1 m)
    above its stance height, the belly clears the typical step between neighbouring blocks
    at R_g = 0.32 (mean |h1 - h2| of two uniform heights: 2 sqrt(3) R_g L / 3 = 3.7 cm), and
    the feet stand wider apart than the hips are high (no roll-over on a tilt below 45°)."""
    from mt_gait.gait import GaitParams
    robot = load_robot(3)
    pybullet, client, position, set_joint = _pybullet_robot(tmp_path, robot)
    sphere = (0.0, 0.0, -robot.leg.length / 2)  # the foot sphere in the foot (knee) frame
    try:
        stance_foot = position("foot_1_left", sphere)
        hip_to_foot_z = -stance_foot[2]
        lift = GaitParams().lift_amplitude
        set_joint("leg_1_left_lift", lift)
        rise = position("foot_1_left", sphere)[2] - stance_foot[2]
    finally:
        pybullet.disconnect(client)
    foot_radius = robot.leg.foot_radius
    assert rise >= 2 * 0.32 * 0.1
    assert rise == pytest.approx(robot.foot_rise(lift), abs=0.01)
    stance_height = robot.stance_height
    belly = stance_height - robot.module.height / 2
    assert belly > 2 * 3 ** 0.5 * 0.32 * 0.1 / 3
    assert hip_to_foot_z + foot_radius == pytest.approx(stance_height, abs=1e-6)
    half_width = robot.module.width / 2 + robot.leg.radius \
        + robot.leg.length * __import__("math").sin(robot.leg.sprawl)
    assert half_width > stance_height - foot_radius


def test_positive_pitch_raises_the_following_module(tmp_path):
    robot = load_robot(3)
    pybullet, client, position, set_joint = _pybullet_robot(tmp_path, robot)
    try:
        centre = (-robot.module.length / 2, 0.0, 0.0)  # a module's frame is its front joint
        before = position("module_2", centre)[2]
        set_joint("body_1_pitch", 0.3)
        after = position("module_2", centre)[2]
        untouched = position("module_1", centre)[2]
    finally:
        pybullet.disconnect(client)
    assert after - before == pytest.approx(0.05 * __import__("math").sin(0.3), abs=1e-6)
    assert untouched == pytest.approx(0.0, abs=1e-9)
