"""Tests of the plant's pybullet world: the wall placed on the true face, contact read back,
and the URDF checks that refuse an arm the plant cannot drive."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from surface_following.sim.plant_config import PlantConfig
from surface_following.sim.plant_world import (
    build_world,
    disconnect,
    read_contact,
    rotation_from_quaternion,
)
from surface_following_core.errors import ConfigError
from surface_following_core.names import TIP_LINK
from surface_following_core.urdf import tip_radius_from_urdf

URDF_DIR = Path(__file__).resolve().parents[3] / "surface_following_description" / "urdf"
ARM_URDF = URDF_DIR / "two_link_arm.urdf"
WALL_URDF = URDF_DIR / "wall.urdf"


@pytest.fixture
def client() -> Iterator[int]:
    """A private pybullet DIRECT client, disconnected afterwards."""
    cid = p.connect(p.DIRECT)
    yield cid
    disconnect(cid)


def test_the_wall_face_is_the_true_wall_at_the_tip_height(client: int) -> None:
    config = PlantConfig(wall_alpha_rad=0.2, zeta_m=0.004)
    radius = tip_radius_from_urdf(str(ARM_URDF))
    world = build_world(client, config, str(ARM_URDF), str(WALL_URDF), radius, config.true_wall)
    position, orientation = p.getBasePositionAndOrientation(world.wall, physicsClientId=client)
    normal = np.array([math.cos(0.2), math.sin(0.2)])
    expected = config.true_wall.point_m + radius * normal
    np.testing.assert_allclose(position[:2], expected, atol=1e-12)
    assert position[2] == pytest.approx(world.tip_height_m)
    assert p.getEulerFromQuaternion(orientation)[2] == pytest.approx(0.2)
    np.testing.assert_allclose(world.normal_xyz, (*normal, 0.0), atol=1e-15)


def test_an_arm_away_from_the_wall_has_no_contact(client: int) -> None:
    config = PlantConfig()
    radius = tip_radius_from_urdf(str(ARM_URDF))
    world = build_world(client, config, str(ARM_URDF), str(WALL_URDF), radius, config.true_wall)
    p.performCollisionDetection(physicsClientId=client)
    contact = read_contact(client, world.arm, world.wall, world.tip, world.normal_xyz)
    assert contact.points == 0
    assert contact.in_contact is False
    assert contact.normal_force_n == 0.0


def test_an_arm_without_the_tip_link_is_refused(client: int, tmp_path: Path) -> None:
    renamed = tmp_path / "arm.urdf"
    renamed.write_text(ARM_URDF.read_text().replace(f'"{TIP_LINK}"', '"probe_link"'))
    config = PlantConfig()
    with pytest.raises(ConfigError, match=f"pybullet finds no link '{TIP_LINK}'"):
        build_world(client, config, str(renamed), str(WALL_URDF), 0.01, config.true_wall)


def test_quaternion_rotation_is_row_major() -> None:
    half = math.sqrt(0.5)  # 90 degrees about z
    rotation = np.array(rotation_from_quaternion(0.0, 0.0, half, half)).reshape(3, 3)
    np.testing.assert_allclose(rotation, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
