"""URDF parsing against pybullet, hand-lumped bodies and every malformed-file error."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet
import pytest

from surface_following_core.dynamics import mass_matrix
from surface_following_core.errors import ConfigError
from surface_following_core.urdf import (
    JointLimits,
    arm_from_urdf,
    joint_limits_from_urdf,
    links_from_urdf,
    sensor_joint_origin_from_urdf,
    tip_radius_from_urdf,
    tool_params_from_urdf,
)

URDF_DIR = Path(__file__).resolve().parents[2] / "surface_following_description" / "urdf"
ARM_URDF = URDF_DIR / "two_link_arm.urdf"
WALL_URDF = URDF_DIR / "wall.urdf"
G = 9.81

# A small arm whose fixed joint and inertial frames are rotated, to check the lumping by hand.
ROTATED_URDF = """<?xml version="1.0"?>
<robot name="rotated">
  <link name="base_link">
    <inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>
    </inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="100" velocity="10"/>
  </joint>
  <link name="link1">
    <!-- pitch +90 deg: the inertial frame's x axis is link1's -z axis, so Izz = ixx = 0.07 -->
    <inertial><origin xyz="0.3 0.1 0.02" rpy="0 1.5707963267948966 0"/><mass value="5"/>
      <inertia ixx="0.07" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.15"/></inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="50" velocity="10"/>
  </joint>
  <link name="link2">
    <!-- a full tensor: only its zz element, 0.03, enters the planar model -->
    <inertial><origin xyz="0.2 0 0" rpy="0 0 0"/><mass value="2"/>
      <inertia ixx="0.012" ixy="0.003" ixz="0.002" iyy="0.02" iyz="0.001" izz="0.03"/>
    </inertial>
  </link>
  <!-- roll +90 deg: block's y axis is link2's z axis, block's z axis is link2's -y axis -->
  <joint name="mount" type="fixed">
    <parent link="link2"/><child link="block"/>
    <origin xyz="0.4 0 -0.05" rpy="1.5707963267948966 0 0"/>
  </joint>
  <link name="block">
    <inertial><origin xyz="0.01 0.04 0" rpy="0 0 0"/><mass value="1"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.009" iyz="0" izz="0.006"/></inertial>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="block"/><child link="tool_link"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>
</robot>
"""


def _write(tmp_path: Path, text: str, name: str = "arm.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    """The project's arm URDF with one exact, unique piece of text replaced."""
    text = ARM_URDF.read_text()
    assert text.count(old) == 1, old
    return _write(tmp_path, text.replace(old, new))


@pytest.fixture
def client() -> Iterator[int]:
    client_id = pybullet.connect(pybullet.DIRECT)
    pybullet.setGravity(0.0, 0.0, -G, physicsClientId=client_id)
    yield client_id
    pybullet.disconnect(client_id)


def _load(client: int, path: Path) -> int:
    return pybullet.loadURDF(
        str(path),
        useFixedBase=True,
        flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
        physicsClientId=client,
    )


def _link_index(client: int, body: int, link: str) -> int:
    for i in range(pybullet.getNumJoints(body, physicsClientId=client)):
        if pybullet.getJointInfo(body, i, physicsClientId=client)[12].decode() == link:
            return i
    raise AssertionError(link)


def test_rotated_frames_are_lumped_by_the_parallel_axis_theorem(tmp_path: Path) -> None:
    link1, link2, l2 = links_from_urdf(_write(tmp_path, ROTATED_URDF))
    assert link1.length_m == 0.5
    assert link1.mass_kg == 5.0
    assert link1.com_m == pytest.approx(math.hypot(0.3, 0.1))
    assert link1.inertia_kgm2 == pytest.approx(0.07)
    # link2 COM at x = 0.2, block COM at x = 0.41 (its y offset goes to +z), tool at x = 0.45.
    mass = 2.0 + 1.0 + 0.1
    com = (2.0 * 0.2 + 1.0 * 0.41 + 0.1 * 0.45) / mass
    inertia = (
        0.03
        + 2.0 * (0.2 - com) ** 2
        + 0.009
        + 1.0 * (0.41 - com) ** 2
        + 1e-5
        + 0.1 * (0.45 - com) ** 2
    )
    assert l2 == pytest.approx(0.45)
    assert link2.length_m == pytest.approx(0.45)
    assert link2.mass_kg == pytest.approx(mass)
    assert link2.com_m == pytest.approx(com)
    assert link2.inertia_kgm2 == pytest.approx(inertia)


@pytest.mark.parametrize("urdf", ["project", "rotated"])
def test_beta_from_urdf_reproduces_pybullet_mass_matrix(
    client: int, tmp_path: Path, urdf: str
) -> None:
    path = ARM_URDF if urdf == "project" else _write(tmp_path, ROTATED_URDF)
    arm = arm_from_urdf(path)
    body = _load(client, path)
    for q in ([0.0, 0.0], [0.3, math.pi / 2], [-1.0, 2.5], [2.0, -0.7]):
        reference = np.array(pybullet.calculateMassMatrix(body, q, physicsClientId=client))
        np.testing.assert_allclose(
            mass_matrix(arm.beta_array(), np.array(q)), reference, rtol=1e-9, atol=0.0
        )


def test_project_arm_lengths_and_masses_match_pybullet(client: int) -> None:
    link1, link2, l2 = links_from_urdf(ARM_URDF)
    body = _load(client, ARM_URDF)
    masses = [
        pybullet.getDynamicsInfo(body, i, physicsClientId=client)[0]
        for i in range(pybullet.getNumJoints(body, physicsClientId=client))
    ]
    assert link1.mass_kg == pytest.approx(masses[0])
    assert link2.mass_kg == pytest.approx(sum(masses[1:]))
    tool = _link_index(client, body, "tool_link")
    for joint in range(2):
        pybullet.resetJointState(body, joint, 0.0, physicsClientId=client)
    stretched = pybullet.getLinkState(
        body, tool, computeForwardKinematics=True, physicsClientId=client
    )[4]
    elbow = pybullet.getLinkState(body, 1, computeForwardKinematics=True, physicsClientId=client)
    assert stretched[0] == pytest.approx(link1.length_m + l2, abs=1e-7)
    assert elbow[4][0] == pytest.approx(link1.length_m, abs=1e-7)
    # The model's link 2 is the whole distal body up to the tip centre.
    assert link2.length_m == l2
    assert 0.0 < link2.com_m < l2


def test_tool_params_predict_pybullet_sensor_reading_at_rest(client: int) -> None:
    mass, com = tool_params_from_urdf(ARM_URDF)
    body = _load(client, ARM_URDF)
    sensor = _link_index(client, body, "ft_sensor_link")
    pybullet.enableJointForceTorqueSensor(body, sensor, True, physicsClientId=client)
    for q in ([0.0, 0.0], [0.8, -1.3]):
        for joint in range(2):
            pybullet.resetJointState(body, joint, q[joint], physicsClientId=client)
        pybullet.setJointMotorControlArray(
            body,
            [0, 1],
            pybullet.VELOCITY_CONTROL,
            targetVelocities=[0.0, 0.0],
            forces=[500.0, 500.0],
            physicsClientId=client,
        )
        for _ in range(20):
            pybullet.stepSimulation(physicsClientId=client)
        wrench = np.array(pybullet.getJointState(body, sensor, physicsClientId=client)[2])
        # Link 2 holds the load up: force (0, 0, m g), torque com x (0, 0, m g), sensor frame.
        support = np.array([0.0, 0.0, mass * G])
        np.testing.assert_allclose(wrench[:3], support, atol=1e-6)
        np.testing.assert_allclose(wrench[3:], np.cross(com, support), atol=1e-6)
    assert np.cross(com, support)[1] != 0.0  # the off-centre tool gives a real torque offset


def test_sensor_joint_origin_is_the_sensor_frame_in_link2(client: int) -> None:
    xyz, rpy = sensor_joint_origin_from_urdf(ARM_URDF)
    body = _load(client, ARM_URDF)
    sensor = _link_index(client, body, "ft_sensor_link")
    for joint in range(2):
        pybullet.resetJointState(body, joint, 0.0, physicsClientId=client)
    link2_frame = pybullet.getLinkState(
        body, 1, computeForwardKinematics=True, physicsClientId=client
    )
    sensor_frame = pybullet.getLinkState(
        body, sensor, computeForwardKinematics=True, physicsClientId=client
    )
    np.testing.assert_allclose(np.subtract(sensor_frame[4], link2_frame[4]), xyz, atol=1e-7)
    np.testing.assert_allclose(rpy, np.zeros(3))


def test_tip_radius_and_joint_limits_match_pybullet(client: int) -> None:
    body = _load(client, ARM_URDF)
    tool = _link_index(client, body, "tool_link")
    shapes = pybullet.getCollisionShapeData(body, tool, physicsClientId=client)
    assert len(shapes) == 1
    assert shapes[0][2] == pybullet.GEOM_SPHERE
    assert tip_radius_from_urdf(ARM_URDF) == pytest.approx(shapes[0][3][0])
    limits = joint_limits_from_urdf(ARM_URDF)
    for joint, limit in enumerate(limits):
        lower, upper, effort, velocity = pybullet.getJointInfo(
            body, joint, physicsClientId=client
        )[8:12]
        assert limit == JointLimits(
            lower_rad=lower, upper_rad=upper, effort_nm=effort, velocity_radps=velocity
        )
    # The paper's motor limits (Sec. 4.1): 245 N m, 40 N m, 3 rev/s.
    assert [limit.effort_nm for limit in limits] == [245.0, 40.0]
    for limit in limits:
        assert limit.velocity_radps == pytest.approx(3 * 2 * math.pi, abs=1e-3)


@pytest.mark.parametrize("alpha", [0.0, 0.3, -0.5])
def test_wall_face_is_its_local_x_zero_plane(client: int, alpha: float) -> None:
    wall = pybullet.loadURDF(str(WALL_URDF), useFixedBase=True, physicsClientId=client)
    face = np.array([0.55, -0.1, 0.10])
    pybullet.resetBasePositionAndOrientation(
        wall, face.tolist(), pybullet.getQuaternionFromEuler([0, 0, alpha]), physicsClientId=client
    )
    normal = np.array([math.cos(alpha), math.sin(alpha), 0.0])
    tangent = np.array([-math.sin(alpha), math.cos(alpha), 0.0])
    for s in (-0.3, 0.0, 0.25):
        start = face + s * tangent - 0.2 * normal
        hit = pybullet.rayTest(
            start.tolist(), (start + 0.4 * normal).tolist(), physicsClientId=client
        )[0]
        assert hit[0] == wall
        np.testing.assert_allclose(hit[3], face + s * tangent, atol=1e-6)
        # The plate is 0.02 m thick: a ray coming back from behind exits at x = 0.02.
        back = pybullet.rayTest(
            (start + 0.4 * normal).tolist(), start.tolist(), physicsClientId=client
        )[0]
        np.testing.assert_allclose(back[3], face + s * tangent + 0.02 * normal, atol=1e-6)
    pybullet.removeBody(wall, physicsClientId=client)


def test_missing_and_malformed_files_raise_config_error(tmp_path: Path) -> None:
    missing = tmp_path / "nope.urdf"
    with pytest.raises(ConfigError, match=r"URDF file not found: .*nope\.urdf"):
        arm_from_urdf(missing)
    with pytest.raises(ConfigError, match=r"cannot read URDF .*bad\.urdf"):
        arm_from_urdf(_write(tmp_path, "<robot><link></robot>", "bad.urdf"))
    with pytest.raises(ConfigError, match="root element must be <robot>, got <sdf>"):
        arm_from_urdf(_write(tmp_path, "<sdf/>", "sdf.urdf"))


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('joint name="joint2"', 'joint name="elbow"', "no joint named 'joint2'"),
        (
            '<joint name="joint2" type="revolute">',
            '<joint name="joint2" type="prismatic">',
            "joint 'joint2' must be of type revolute or continuous, got 'prismatic'",
        ),
        (
            '<origin xyz="0.40 0 0" rpy="0 0 0"/>\n    <axis xyz="0 0 1"/>',
            '<origin xyz="0.40 0 0" rpy="0 0 0"/>\n    <axis xyz="0 1 0"/>',
            r"joint 'joint2' axis must be \+z, got \[0.0, 1.0, 0.0\]",
        ),
        (
            '<origin xyz="0 0 0.25" rpy="0 0 0"/>',
            '<origin xyz="0.1 0 0.25" rpy="0 0 0"/>',
            r"joint 'joint1' must sit on the base z axis \(x = y = 0\)",
        ),
        (
            '<origin xyz="0.40 0 0" rpy="0 0 0"/>',
            '<origin xyz="0.40 0 0" rpy="0 0 0.1"/>',
            "joint 'joint2' origin must have rpy = 0",
        ),
        (
            '<origin xyz="0.40 0 0" rpy="0 0 0"/>',
            '<origin xyz="0.40 0.02 0" rpy="0 0 0"/>',
            r"joint 'joint2' must sit at \(l1 > 0, 0, z\)",
        ),
        (
            '<origin xyz="0 0 -0.115" rpy="0 0 0"/>',
            '<origin xyz="0 0.01 -0.115" rpy="0 0 0"/>',
            r"the tip centre must sit at \(l2 > 0, 0, z\) in link 'link2'",
        ),
        (
            '<origin xyz="0.005 0 0.07" rpy="0 0 0"/>',
            '<origin xyz="0.005 0.01 0.07" rpy="0 0 0"/>',
            "is off the line from joint 2 to the tip by y=",
        ),
        (
            '<joint name="tool_joint" type="fixed">',
            '<joint name="tool_joint" type="revolute">',
            r"joint 'tool_joint' \(revolute\) moves relative to link 'link2'",
        ),
        (
            '<mass value="0.3"/>',
            '<mass value="-0.3"/>',
            "link 'ft_sensor_link' mass must be >= 0, got -0.3",
        ),
        (
            '<mass value="0.3"/>',
            '<mass value="heavy"/>',
            r"link 'ft_sensor_link' <mass> value='heavy' is not a number",
        ),
        (
            '<origin xyz="0.35 0 -0.035" rpy="0 0 0"/>',
            '<origin xyz="0.35 0" rpy="0 0 0"/>',
            r"joint 'ft_sensor_joint' <origin xyz> must be 3 finite numbers, got '0.35 0'",
        ),
        (
            '<sphere radius="0.01"/>\n      </geometry>\n    </collision>',
            '<box size="0.01 0.01 0.01"/>\n      </geometry>\n    </collision>',
            "link 'tool_link' must have exactly one sphere collision",
        ),
        (
            '<child link="link2"/>',
            '<child link="link_two"/>',
            "joint 'joint2' names the unknown link 'link_two'",
        ),
    ],
)
def test_malformed_arm_urdf_raises_config_error_naming_the_element(
    tmp_path: Path, old: str, new: str, message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        arm_from_urdf(_variant(tmp_path, old, new))


@pytest.mark.parametrize(
    "inertia",
    [
        'ixx="1.33e-4" ixy="0" ixz="0" iyy="1.33e-4" iyz="0" izz="3.0e-4"',
        'ixx="-1.33e-4" ixy="0" ixz="0" iyy="1.33e-4" iyz="0" izz="1.0e-4"',
    ],
)
def test_a_non_physical_inertia_is_rejected(tmp_path: Path, inertia: str) -> None:
    # pybullet would silently replace it by zero; the model must not disagree with it.
    path = _variant(
        tmp_path,
        'ixx="1.33e-4" ixy="0" ixz="0" iyy="1.33e-4" iyz="0" izz="2.11e-4"',
        inertia,
    )
    with pytest.raises(ConfigError, match="link 'ft_sensor_link' <inertia> is not physical"):
        arm_from_urdf(path)


def test_a_link_without_inertial_is_rejected(tmp_path: Path) -> None:
    path = _variant(
        tmp_path,
        """    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="1.33e-4" ixy="0" ixz="0" iyy="1.33e-4" iyz="0" izz="2.11e-4"/>
    </inertial>
""",
        "",
    )
    with pytest.raises(ConfigError, match="link 'ft_sensor_link' has no <inertial>"):
        arm_from_urdf(path)
    with pytest.raises(ConfigError, match="link 'ft_sensor_link' has no <inertial>"):
        tool_params_from_urdf(path)


def test_sensor_and_tip_helpers_reject_wrong_names(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="joint 'joint2' must be of type fixed"):
        tool_params_from_urdf(ARM_URDF, sensor_joint="joint2")
    with pytest.raises(ConfigError, match="no joint named 'sensor'"):
        sensor_joint_origin_from_urdf(ARM_URDF, sensor_joint="sensor")
    with pytest.raises(ConfigError, match=r"no link named 'probe' \(the tool tip\)"):
        tip_radius_from_urdf(ARM_URDF, tip_link="probe")
    with pytest.raises(ConfigError, match="tip link 'base_link' is not rigidly attached"):
        arm_from_urdf(ARM_URDF, tip_link="base_link")


def test_joint_limits_need_effort_and_an_ordered_range(tmp_path: Path) -> None:
    no_effort = _variant(
        tmp_path,
        'effort="40.0" velocity="18.85"',
        'velocity="18.85"',
    )
    with pytest.raises(ConfigError, match=r"joint 'joint2' <limit> has no attribute 'effort'"):
        joint_limits_from_urdf(no_effort)
    reversed_range = _variant(tmp_path, 'lower="-2.6" upper="2.6"', 'lower="2.6" upper="-2.6"')
    with pytest.raises(ConfigError, match="needs effort > 0, velocity > 0 and lower < upper"):
        joint_limits_from_urdf(reversed_range)
