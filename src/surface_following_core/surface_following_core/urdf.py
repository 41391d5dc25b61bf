"""Read the arm's true parameters from its URDF (the simulator's single source of truth).

Only ``xml.etree`` is used. The planar model needs:

* ``joint1`` and ``joint2`` revolute about +z, ``joint1`` at the base origin (x = y = 0) with
  no rotation, ``joint2`` at ``(l1, 0, z)`` in link 1's frame with no rotation, so that
  ``q = 0`` is the arm stretched along base +x (docs/conventions.md);
* every body rigidly attached (fixed joints) to link 1 lumped into link 1, and every body
  rigidly attached to link 2 (F/T sensor, tool) lumped into link 2 with the parallel-axis
  theorem; the lumped COM of link 2 must lie on the line from joint 2 to the tip;
* the tip: the centre of the sphere collision of ``tool_link``, at ``(l2, 0, z)`` in link 2's
  frame.

Only in-plane quantities enter the model: COM distances are measured in the x-y plane and
inertias about the z axis through the (lumped) COM.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from surface_following_core.arrays import FloatArray
from surface_following_core.errors import ConfigError
from surface_following_core.names import JOINT_NAMES, SENSOR_JOINT, TIP_LINK
from surface_following_core.params import ArmParams, LinkParams

# Geometric checks are on numbers typed into the URDF: they must hold to rounding.
_TOL = 1e-9


@dataclass(frozen=True)
class JointLimits:
    """Limits of one revolute joint as written in the URDF ``<limit>`` tag."""

    lower_rad: float
    upper_rad: float
    effort_nm: float
    velocity_radps: float


@dataclass(frozen=True)
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    xyz: FloatArray
    rpy: FloatArray
    axis: FloatArray
    element: ET.Element


@dataclass(frozen=True)
class _Inertial:
    mass_kg: float
    com: FloatArray  # in the link frame
    tensor: FloatArray  # about the COM, in the link frame


@dataclass(frozen=True)
class _Model:
    path: str
    links: dict[str, ET.Element]
    joints: dict[str, _Joint]
    child_joints: dict[str, list[_Joint]]


def _rotation(rpy: FloatArray) -> FloatArray:
    """URDF fixed-axis roll-pitch-yaw: ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    cr, sr = math.cos(rpy[0]), math.sin(rpy[0])
    cp, sp = math.cos(rpy[1]), math.sin(rpy[1])
    cy, sy = math.cos(rpy[2]), math.sin(rpy[2])
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _floats(path: str, where: str, text: str | None, count: int, default: str) -> FloatArray:
    raw = default if text is None else text
    try:
        values = np.array([float(item) for item in raw.split()], dtype=float)
    except ValueError as exc:
        raise ConfigError(f"{path}: {where} must be {count} numbers, got {raw!r}") from exc
    if values.shape != (count,) or not np.isfinite(values).all():
        raise ConfigError(f"{path}: {where} must be {count} finite numbers, got {raw!r}")
    return values


def _number(path: str, where: str, element: ET.Element, attribute: str) -> float:
    raw = element.get(attribute)
    if raw is None:
        raise ConfigError(f"{path}: {where} has no attribute {attribute!r}")
    try:
        value = float(raw)
    except ValueError as exc:
        raise ConfigError(f"{path}: {where} {attribute}={raw!r} is not a number") from exc
    if not math.isfinite(value):
        raise ConfigError(f"{path}: {where} {attribute}={raw!r} is not finite")
    return value


def _origin(path: str, where: str, parent: ET.Element) -> tuple[FloatArray, FloatArray]:
    origin = parent.find("origin")
    if origin is None:
        return np.zeros(3), np.zeros(3)
    xyz = _floats(path, f"{where} <origin xyz>", origin.get("xyz"), 3, "0 0 0")
    rpy = _floats(path, f"{where} <origin rpy>", origin.get("rpy"), 3, "0 0 0")
    return xyz, rpy


def _load(path: str | os.PathLike[str]) -> _Model:
    name = os.fspath(path)
    try:
        root = ET.parse(name).getroot()
    except FileNotFoundError as exc:
        raise ConfigError(f"URDF file not found: {name!r}") from exc
    except (OSError, ET.ParseError) as exc:
        raise ConfigError(f"cannot read URDF {name!r}: {exc}") from exc
    if root.tag != "robot":
        raise ConfigError(f"{name}: root element must be <robot>, got <{root.tag}>")
    links: dict[str, ET.Element] = {}
    for link in root.findall("link"):
        link_name = link.get("name")
        if not link_name:
            raise ConfigError(f"{name}: a <link> has no name")
        links[link_name] = link
    joints: dict[str, _Joint] = {}
    child_joints: dict[str, list[_Joint]] = {}
    for element in root.findall("joint"):
        joint_name = element.get("name")
        if not joint_name:
            raise ConfigError(f"{name}: a <joint> has no name")
        where = f"joint {joint_name!r}"
        parent = element.find("parent")
        child = element.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise ConfigError(f"{name}: {where} needs <parent link=...> and <child link=...>")
        for link_name in (parent.get("link"), child.get("link")):
            if link_name not in links:
                raise ConfigError(f"{name}: {where} names the unknown link {link_name!r}")
        xyz, rpy = _origin(name, where, element)
        axis_element = element.find("axis")
        axis = _floats(
            name,
            f"{where} <axis xyz>",
            None if axis_element is None else axis_element.get("xyz"),
            3,
            "1 0 0",
        )
        joint = _Joint(
            name=joint_name,
            kind=element.get("type", ""),
            parent=str(parent.get("link")),
            child=str(child.get("link")),
            xyz=xyz,
            rpy=rpy,
            axis=axis,
            element=element,
        )
        joints[joint_name] = joint
        child_joints.setdefault(joint.parent, []).append(joint)
    return _Model(path=name, links=links, joints=joints, child_joints=child_joints)


def _joint(model: _Model, name: str, kinds: tuple[str, ...]) -> _Joint:
    joint = model.joints.get(name)
    if joint is None:
        raise ConfigError(f"{model.path}: no joint named {name!r}")
    if joint.kind not in kinds:
        raise ConfigError(
            f"{model.path}: joint {name!r} must be of type {' or '.join(kinds)}, "
            f"got {joint.kind!r}"
        )
    return joint


def _inertial(model: _Model, link_name: str) -> _Inertial:
    where = f"link {link_name!r}"
    inertial = model.links[link_name].find("inertial")
    if inertial is None:
        # pybullet would silently give such a link 1 kg and unit inertia.
        raise ConfigError(f"{model.path}: {where} has no <inertial>; every link needs one")
    mass_element = inertial.find("mass")
    inertia = inertial.find("inertia")
    if mass_element is None or inertia is None:
        raise ConfigError(f"{model.path}: {where} <inertial> needs <mass> and <inertia>")
    mass = _number(model.path, f"{where} <mass>", mass_element, "value")
    if mass < 0.0:
        raise ConfigError(f"{model.path}: {where} mass must be >= 0, got {mass!r}")
    xyz, rpy = _origin(model.path, f"{where} <inertial>", inertial)
    i = {
        key: _number(model.path, f"{where} <inertia>", inertia, key)
        for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    }
    tensor = np.array(
        [
            [i["ixx"], i["ixy"], i["ixz"]],
            [i["ixy"], i["iyy"], i["iyz"]],
            [i["ixz"], i["iyz"], i["izz"]],
        ]
    )
    # pybullet silently zeroes an inertia whose principal moments break these rules.
    moments = np.linalg.eigvalsh(tensor)
    slack = 1e-12 * max(1.0, float(np.abs(moments).max()))
    if moments[0] < -slack or moments[2] > moments[0] + moments[1] + slack:
        raise ConfigError(
            f"{model.path}: {where} <inertia> is not physical: principal moments "
            f"{moments.tolist()} must be >= 0 and each <= the sum of the other two"
        )
    rotation = _rotation(rpy)
    return _Inertial(mass_kg=mass, com=xyz, tensor=rotation @ tensor @ rotation.T)


def _rigid_bodies(
    model: _Model, root: str, allowed_moving: tuple[str, ...] = ()
) -> dict[str, tuple[FloatArray, FloatArray]]:
    """Links rigidly attached to ``root`` (through fixed joints), with their frames.

    Returns ``{link: (R, p)}`` where ``x_root = R x_link + p``. A non-fixed joint in the
    subtree is an error unless it is in ``allowed_moving`` (whose subtree is skipped).
    """
    frames = {root: (np.eye(3), np.zeros(3))}
    pending = [root]
    while pending:
        parent = pending.pop()
        rotation, position = frames[parent]
        for joint in model.child_joints.get(parent, []):
            if joint.name in allowed_moving:
                continue
            if joint.kind != "fixed":
                raise ConfigError(
                    f"{model.path}: joint {joint.name!r} ({joint.kind}) moves relative to "
                    f"link {root!r}; the two-link model has no such joint"
                )
            frames[joint.child] = (
                rotation @ _rotation(joint.rpy),
                rotation @ joint.xyz + position,
            )
            pending.append(joint.child)
    return frames


def _lump(
    model: _Model, frames: dict[str, tuple[FloatArray, FloatArray]]
) -> tuple[float, FloatArray, FloatArray]:
    """Total mass [kg], COM (3,) [m] and inertia tensor about that COM (3, 3) [kg m^2]."""
    parts = []
    for link_name, (rotation, position) in frames.items():
        inertial = _inertial(model, link_name)
        parts.append(
            (
                inertial.mass_kg,
                rotation @ inertial.com + position,
                rotation @ inertial.tensor @ rotation.T,
            )
        )
    mass = float(sum(part[0] for part in parts))
    if mass <= 0.0:
        raise ConfigError(f"{model.path}: links {sorted(frames)} have zero total mass")
    com = np.asarray(sum(part[0] * part[1] for part in parts) / mass, dtype=float)
    tensor = np.zeros((3, 3))
    for part_mass, part_com, part_tensor in parts:
        r = part_com - com
        tensor += part_tensor + part_mass * (float(r @ r) * np.eye(3) - np.outer(r, r))
    return mass, com, tensor


def _check_planar_joint(model: _Model, joint: _Joint) -> None:
    axis_norm = float(np.linalg.norm(joint.axis))
    if axis_norm == 0.0 or np.abs(joint.axis / axis_norm - [0.0, 0.0, 1.0]).max() > _TOL:
        raise ConfigError(
            f"{model.path}: joint {joint.name!r} axis must be +z, got {joint.axis.tolist()}"
        )
    if np.abs(joint.rpy).max() > _TOL:
        raise ConfigError(
            f"{model.path}: joint {joint.name!r} origin must have rpy = 0 (q = 0 is the "
            f"stretched arm along base +x), got {joint.rpy.tolist()}"
        )


def _tip_sphere(model: _Model, tip_link: str) -> tuple[FloatArray, float]:
    """Centre (3,) in ``tip_link``'s frame [m] and radius [m] of its sphere collision."""
    link = model.links.get(tip_link)
    if link is None:
        raise ConfigError(f"{model.path}: no link named {tip_link!r} (the tool tip)")
    spheres = [
        (collision, sphere)
        for collision in link.findall("collision")
        if (sphere := collision.find("geometry/sphere")) is not None
    ]
    if len(spheres) != 1:
        raise ConfigError(
            f"{model.path}: link {tip_link!r} must have exactly one sphere collision "
            f"(the tip), found {len(spheres)}"
        )
    where = f"link {tip_link!r} tip <collision>"
    collision, sphere = spheres[0]
    centre, _ = _origin(model.path, where, collision)
    radius = _number(model.path, f"{where} <sphere>", sphere, "radius")
    if radius <= 0.0:
        raise ConfigError(f"{model.path}: {where} sphere radius must be > 0, got {radius!r}")
    return centre, radius


def links_from_urdf(
    path: str | os.PathLike[str],
    *,
    joint1: str = JOINT_NAMES[0],
    joint2: str = JOINT_NAMES[1],
    tip_link: str = TIP_LINK,
) -> tuple[LinkParams, LinkParams, float]:
    """Return ``(link1, link2, l2)``: lumped link parameters and joint 2 to tip centre [m].

    ``link2`` is the rigid body distal to joint 2 (link 2, sensor and tool lumped); its
    ``length_m`` is ``l2``.
    """
    model = _load(path)
    first = _joint(model, joint1, ("revolute", "continuous"))
    second = _joint(model, joint2, ("revolute", "continuous"))
    _check_planar_joint(model, first)
    _check_planar_joint(model, second)
    if np.abs(first.xyz[:2]).max() > _TOL:
        raise ConfigError(
            f"{model.path}: joint {joint1!r} must sit on the base z axis (x = y = 0), got "
            f"xyz={first.xyz.tolist()}"
        )
    if second.parent != first.child:
        raise ConfigError(
            f"{model.path}: joint {joint2!r} must be a child of link {first.child!r}, "
            f"got parent {second.parent!r}"
        )
    l1 = float(second.xyz[0])
    if l1 <= 0.0 or abs(second.xyz[1]) > _TOL:
        raise ConfigError(
            f"{model.path}: joint {joint2!r} must sit at (l1 > 0, 0, z) in link "
            f"{first.child!r}, got xyz={second.xyz.tolist()}"
        )

    mass1, com1, tensor1 = _lump(model, _rigid_bodies(model, first.child, (joint2,)))
    frames2 = _rigid_bodies(model, second.child)
    mass2, com2, tensor2 = _lump(model, frames2)
    if tip_link not in frames2:
        raise ConfigError(
            f"{model.path}: tip link {tip_link!r} is not rigidly attached to link {second.child!r}"
        )
    rotation, position = frames2[tip_link]
    tip = rotation @ _tip_sphere(model, tip_link)[0] + position
    if tip[0] <= 0.0 or abs(tip[1]) > _TOL:
        raise ConfigError(
            f"{model.path}: the tip centre must sit at (l2 > 0, 0, z) in link "
            f"{second.child!r}, got {tip.tolist()}"
        )
    if abs(com2[1]) > _TOL:
        raise ConfigError(
            f"{model.path}: the COM of the body distal to {joint2!r} is off the line from "
            f"joint 2 to the tip by y={com2[1]!r} m; the 3-parameter model cannot hold it"
        )
    l2 = float(tip[0])
    link1 = LinkParams(
        length_m=l1,
        mass_kg=mass1,
        com_m=math.hypot(com1[0], com1[1]),
        inertia_kgm2=float(tensor1[2, 2]),
    )
    link2 = LinkParams(
        length_m=l2, mass_kg=mass2, com_m=float(com2[0]), inertia_kgm2=float(tensor2[2, 2])
    )
    return link1, link2, l2


def arm_from_urdf(
    path: str | os.PathLike[str],
    *,
    joint1: str = JOINT_NAMES[0],
    joint2: str = JOINT_NAMES[1],
    tip_link: str = TIP_LINK,
) -> ArmParams:
    """The arm's planar model ``(l1, l2, beta)`` from its URDF."""
    link1, link2, l2 = links_from_urdf(path, joint1=joint1, joint2=joint2, tip_link=tip_link)
    return ArmParams.from_links(link1, link2, l2)


def tool_params_from_urdf(
    path: str | os.PathLike[str], *, sensor_joint: str = SENSOR_JOINT
) -> tuple[float, FloatArray]:
    """Load carried by the F/T sensor: ``(mass_kg, com_in_sensor_m (3,))``.

    The load is every link rigidly attached distal to ``sensor_joint`` (the sensor link and
    the tool), as the simulator's joint F/T sensor measures it; its COM is expressed in the
    sensor frame (the frame of the joint's child link).
    """
    model = _load(path)
    joint = _joint(model, sensor_joint, ("fixed",))
    mass, com, _ = _lump(model, _rigid_bodies(model, joint.child))
    return mass, com


def sensor_joint_origin_from_urdf(
    path: str | os.PathLike[str], *, sensor_joint: str = SENSOR_JOINT
) -> tuple[FloatArray, FloatArray]:
    """Origin of ``sensor_joint`` in its parent link's frame: ``(xyz_m (3,), rpy_rad (3,))``."""
    model = _load(path)
    joint = _joint(model, sensor_joint, ("fixed",))
    return joint.xyz.copy(), joint.rpy.copy()


def tip_radius_from_urdf(path: str | os.PathLike[str], *, tip_link: str = TIP_LINK) -> float:
    """Radius [m] of the tool's tip sphere (its collision sphere)."""
    return _tip_sphere(_load(path), tip_link)[1]


def joint_limits_from_urdf(
    path: str | os.PathLike[str], *, joint1: str = JOINT_NAMES[0], joint2: str = JOINT_NAMES[1]
) -> tuple[JointLimits, JointLimits]:
    """``<limit>`` tags of the two arm joints."""
    model = _load(path)
    result = []
    for name in (joint1, joint2):
        joint = _joint(model, name, ("revolute", "continuous"))
        limit = joint.element.find("limit")
        where = f"joint {name!r} <limit>"
        if limit is None:
            raise ConfigError(f"{model.path}: joint {name!r} has no <limit>")
        effort = _number(model.path, where, limit, "effort")
        velocity = _number(model.path, where, limit, "velocity")
        if joint.kind == "continuous":
            lower, upper = -math.inf, math.inf
        else:
            lower = _number(model.path, where, limit, "lower")
            upper = _number(model.path, where, limit, "upper")
        if effort <= 0.0 or velocity <= 0.0 or not lower < upper:
            raise ConfigError(
                f"{model.path}: {where} needs effort > 0, velocity > 0 and lower < upper, got "
                f"effort={effort}, velocity={velocity}, lower={lower}, upper={upper}"
            )
        result.append(
            JointLimits(
                lower_rad=lower, upper_rad=upper, effort_nm=effort, velocity_radps=velocity
            )
        )
    return result[0], result[1]
