"""A World in pybullet, for the simulator: each body as a URDF built from its primitives, objects with mass and
grasping friction, each cabinet's drawer on a prismatic joint. Here, not in the world model, so that only the
simulator side needs pybullet."""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pybullet
from scipy.spatial.transform import Rotation

from rlgp_core.errors import RlgpError
from rlgp_core.world import Body, Drawer, Primitive, World, xyz_rpy_from_X

OBJECT_MASS = 0.1  # kg, light enough for the HSR gripper
OBJECT_FRICTION = 1.0  # high lateral friction so a parallel gripper holds objects in pybullet
DRAWER_MASS = 0.5
DRAWER_JOINT_FRICTION = 5.0  # N: the pybullet drawer stays where it is left unless pulled


@dataclass(frozen=True, eq=False)
class PybulletScene:
    client_id: int
    body_ids: dict[str, int]
    drawer_joint: dict[str, tuple[int, int]]  # drawer name -> (cabinet body id, prismatic joint index)
    geometry_links: dict[str, tuple[int, int]]  # geometry name -> (body id, link index; -1 = base)


def _urdf_origin(X: np.ndarray) -> str:
    xyz, rpy = xyz_rpy_from_X(X)
    return f'<origin xyz="{" ".join(repr(v) for v in xyz)}" rpy="{" ".join(repr(v) for v in rpy)}"/>'


def _urdf_geometry(primitive: Primitive) -> str:
    if primitive.shape == "box":
        return f'<geometry><box size="{" ".join(repr(s) for s in primitive.size)}"/></geometry>'
    radius, height = primitive.size
    return f'<geometry><cylinder radius="{radius!r}" length="{height!r}"/></geometry>'


def _urdf_inertia(mass: float, primitives: Sequence[Primitive]) -> str:
    """Inertia of a solid box / cylinder about the link frame (the first primitive stands for the link)."""
    primitive = primitives[0]
    if primitive.shape == "box":
        sx, sy, sz = primitive.size
        ixx, iyy, izz = mass * (sy**2 + sz**2) / 12, mass * (sx**2 + sz**2) / 12, mass * (sx**2 + sy**2) / 12
    else:
        radius, height = primitive.size
        ixx = iyy = mass * (3 * radius**2 + height**2) / 12
        izz = mass * radius**2 / 2
    return (
        f'<inertial><mass value="{mass!r}"/><inertia ixx="{ixx!r}" ixy="0" ixz="0" iyy="{iyy!r}" iyz="0" '
        f'izz="{izz!r}"/></inertial>'
    )


def _urdf_link(name: str, primitives: Sequence[Primitive], mass: float) -> str:
    parts = [
        f'<link name="{name}">',
        _urdf_inertia(mass, primitives)
        if mass > 0
        else '<inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>',
    ]
    for primitive in primitives:
        origin, geometry = _urdf_origin(primitive.X_BP), _urdf_geometry(primitive)
        rgba = " ".join(repr(c) for c in primitive.rgba)
        parts.append(
            f'<visual name="{primitive.name}">{origin}{geometry}'
            f'<material name="{name}_{primitive.name}"><color rgba="{rgba}"/></material></visual>'
        )
        parts.append(f'<collision name="{primitive.name}">{origin}{geometry}</collision>')
    parts.append("</link>")
    return "".join(parts)


def _body_urdf(body: Body, drawer: Drawer | None, X_CD0: np.ndarray | None) -> str:
    parts = [
        f'<robot name="{body.name}">',
        _urdf_link(body.name, body.primitives, OBJECT_MASS if body.movable else 0.0),
    ]
    if drawer is not None:
        if X_CD0 is None:  # the caller passes the drawer's pose with the drawer
            raise ValueError(f"body '{body.name}': drawer '{drawer.name}' without its pose in the cabinet")
        parts.append(_urdf_link(drawer.name, drawer.primitives, DRAWER_MASS))
        parts.append(
            f'<joint name="{drawer.name}_joint" type="prismatic"><parent link="{body.name}"/>'
            f'<child link="{drawer.name}"/>{_urdf_origin(X_CD0)}<axis xyz="1 0 0"/>'
            f'<limit lower="0" upper="{drawer.max_opening!r}" effort="100" velocity="0.5"/></joint>'
        )
    parts.append("</robot>")
    return "".join(parts)


def load_into_pybullet(world: World, client_id: int) -> PybulletScene:
    """Add every body to a pybullet client: static bodies fixed (mass 0), objects 0.1 kg with grasping friction,
    each cabinet as a multibody whose drawer slides on a prismatic joint limited to [0, max_opening]."""
    body_ids: dict[str, int] = {}
    drawer_joint: dict[str, tuple[int, int]] = {}
    geometry_links: dict[str, tuple[int, int]] = {}
    drawers_of = {drawer.cabinet: drawer for drawer in world.drawers.values()}
    with tempfile.TemporaryDirectory(prefix="rlgp_world_") as directory:
        for body in world.bodies.values():
            drawer = drawers_of.get(body.name)
            X_CD0 = np.linalg.inv(body.X_WB) @ drawer.X_WD0 if drawer is not None else None
            path = Path(directory) / f"{body.name}.urdf"
            path.write_text(_body_urdf(body, drawer, X_CD0))
            quaternion = Rotation.from_matrix(body.X_WB[:3, :3]).as_quat()  # x, y, z, w like pybullet
            body_id = pybullet.loadURDF(
                str(path),
                body.X_WB[:3, 3].tolist(),
                quaternion.tolist(),
                useFixedBase=not body.movable,
                flags=pybullet.URDF_USE_IMPLICIT_CYLINDER | pybullet.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=client_id,
            )
            if body_id < 0:
                raise RlgpError(f"world '{world.name}': pybullet could not load body '{body.name}'")
            body_ids[body.name] = body_id
            geometry_links.update({f"{body.name}/{p.name}": (body_id, -1) for p in body.primitives})
            if body.movable:
                pybullet.changeDynamics(
                    body_id,
                    -1,
                    lateralFriction=OBJECT_FRICTION,
                    spinningFriction=0.002,
                    rollingFriction=0.0001,
                    physicsClientId=client_id,
                )
            if drawer is not None:
                drawer_joint[drawer.name] = (body_id, 0)
                geometry_links.update({f"{drawer.name}/{p.name}": (body_id, 0) for p in drawer.primitives})
                pybullet.resetJointState(body_id, 0, drawer.opening, physicsClientId=client_id)
                pybullet.setJointMotorControl2(
                    body_id,
                    0,
                    pybullet.VELOCITY_CONTROL,
                    targetVelocity=0.0,
                    force=DRAWER_JOINT_FRICTION,
                    physicsClientId=client_id,
                )
    return PybulletScene(client_id, body_ids, drawer_joint, geometry_links)
