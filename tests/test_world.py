"""World model: scene files, coal and pybullet back ends, validation, seeded generators, top-down plot."""

from __future__ import annotations

import math
from pathlib import Path

import coal
import numpy as np
import pybullet
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from rlgp_bringup_scripts.plotting import plot_world_top_down, save_top_down
from rlgp_bringup_scripts.pybullet_scene import load_into_pybullet
from rlgp_core import scenes
from rlgp_core.errors import ConfigError, QueryError
from rlgp_core.world import (
    PALETTE,
    World,
    X_from_xyz_rpy,
    load_world,
    rotation_from_rpy,
    rpy_from_rotation,
    save_world,
    world_from_dict,
)

ROOT = Path(__file__).resolve().parents[1]
WORLDS = ROOT / "ros_ws" / "src" / "rlgp_description" / "config" / "worlds"
BAD = Path(__file__).resolve().parent / "data" / "bad_worlds"
KINDS = ("pick_and_place", "sorting", "table_clearing", "pr2_pick_and_place")
PROBE_RADIUS = 5e-4
# pybullet rounds box edges and corners by its 1 mm collision margin and works in float32: near the surface
# its inside/outside answer may differ from the exact one
PYBULLET_SURFACE_BAND = 2e-3


@pytest.fixture(scope="module")
def saved() -> dict[str, World]:
    return {kind: load_world(WORLDS / f"{kind}.yaml") for kind in KINDS}


@pytest.fixture()
def client():
    client_id = pybullet.connect(pybullet.DIRECT)
    yield client_id
    pybullet.disconnect(client_id)


def coal_signed_distance(geometry, x_W: np.ndarray) -> float:
    """Signed distance from a point to one coal geometry, through coal's GJK/EPA on a tiny sphere."""
    sphere = coal.Sphere(PROBE_RADIUS)
    distance = coal.distance(
        geometry.geometry,
        coal.Transform3s(geometry.X_WG[:3, :3], geometry.X_WG[:3, 3]),
        sphere,
        coal.Transform3s(np.eye(3), x_W),
        coal.DistanceRequest(),
        coal.DistanceResult(),
    )
    return distance + PROBE_RADIUS


# ----------------------------------------------------------------------------- files and back ends


@pytest.mark.parametrize("kind", KINDS)
def test_saved_scene_is_the_seed_0_generator_output(saved, kind):
    assert saved[kind] == scenes.generate(kind, 0), (
        f"{kind}.yaml is stale: regenerate with python -m rlgp_core.scenes ros_ws/src/rlgp_description/config/worlds"
    )


@pytest.mark.parametrize("kind", KINDS)
def test_every_geometry_appears_in_coal_and_pybullet_with_the_same_shape_and_pose(saved, client, kind):
    world = saved[kind]
    scene = load_into_pybullet(world, client)
    geometries = world.collision_geometries()
    assert set(scene.geometry_links) == {g.name for g in geometries}
    n_pybullet_shapes = sum(
        len(pybullet.getCollisionShapeData(body_id, link, physicsClientId=client))
        for body_id in scene.body_ids.values()
        for link in range(-1, pybullet.getNumJoints(body_id, physicsClientId=client))
    )
    assert n_pybullet_shapes == len(geometries)
    for geometry in geometries:
        primitive = geometry.primitive
        if primitive.shape == "box":
            assert isinstance(geometry.geometry, coal.Box)
            np.testing.assert_allclose(2 * geometry.geometry.halfSide, primitive.size)
            expected = (pybullet.GEOM_BOX, primitive.size)
        else:
            assert isinstance(geometry.geometry, coal.Cylinder)
            assert (geometry.geometry.radius, 2 * geometry.geometry.halfLength) == pytest.approx(primitive.size)
            expected = (pybullet.GEOM_CYLINDER, (primitive.size[1], primitive.size[0], 0.0))
        body_id, link = scene.geometry_links[geometry.name]
        if link == -1:
            position, orientation = pybullet.getBasePositionAndOrientation(body_id, physicsClientId=client)
        else:
            position, orientation = pybullet.getLinkState(
                body_id, link, computeForwardKinematics=True, physicsClientId=client
            )[4:6]
        matches = []
        for shape in pybullet.getCollisionShapeData(body_id, link, physicsClientId=client):
            pose = pybullet.multiplyTransforms(position, orientation, shape[5], shape[6])
            X_WS = np.eye(4)
            X_WS[:3, :3] = np.reshape(pybullet.getMatrixFromQuaternion(pose[1]), (3, 3))
            X_WS[:3, 3] = pose[0]
            same_frame = np.allclose(X_WS[:3, 3], geometry.X_WG[:3, 3], atol=1e-5) and (
                np.allclose(X_WS[:3, :3], geometry.X_WG[:3, :3], atol=1e-5)
                if primitive.shape == "box"
                else np.allclose(X_WS[:3, 2], geometry.X_WG[:3, 2], atol=1e-5)
            )  # a cylinder's axis suffices
            if shape[2] == expected[0] and np.allclose(shape[3], expected[1], atol=1e-6) and same_frame:
                matches.append(shape)
        assert len(matches) >= 1, f"{geometry.name} has no pybullet twin"


@pytest.mark.parametrize("kind", KINDS)
def test_point_in_obstacle_agrees_with_coal_and_pybullet(saved, client, kind):
    world = saved[kind].with_drawer_opening("drawer", 0.15) if kind == "table_clearing" else saved[kind]
    scene = load_into_pybullet(world, client)
    if kind == "table_clearing":
        pybullet.resetJointState(*scene.drawer_joint["drawer"], 0.15, physicsClientId=client)
    probe = pybullet.createMultiBody(
        0.0,
        pybullet.createCollisionShape(pybullet.GEOM_SPHERE, radius=PROBE_RADIUS, physicsClientId=client),
        physicsClientId=client,
    )
    rng = np.random.default_rng(7)
    geometries = world.collision_geometries()
    owner_of = {g.name: g.body for g in geometries}
    agree_coal = agree_pybullet = near_surface = near_surface_disagree = inside = 0
    n_points = 600
    for _ in range(n_points):
        target = geometries[rng.integers(len(geometries))]
        half = (
            np.array(target.primitive.size) / 2
            if target.primitive.shape == "box"
            else np.array([target.primitive.size[0]] * 2 + [target.primitive.size[1] / 2])
        )
        x_W = target.X_WG[:3, :3] @ rng.uniform(-half - 0.02, half + 0.02) + target.X_WG[:3, 3]
        coal_distances = {g.name: coal_signed_distance(g, x_W) for g in geometries}
        nearest = min(coal_distances, key=coal_distances.get)
        exact = world.point_in_obstacle(x_W)
        coal_inside = coal_distances[nearest] <= 0.0
        pybullet.resetBasePositionAndOrientation(probe, x_W.tolist(), (0, 0, 0, 1), physicsClientId=client)
        pybullet_distance = min(
            [
                c[8] + PROBE_RADIUS
                for body_id in scene.body_ids.values()
                for c in pybullet.getClosestPoints(probe, body_id, 0.05, physicsClientId=client)
            ]
            or [0.05]
        )
        inside += coal_inside
        if abs(coal_distances[nearest]) < 1e-6:
            continue  # on a surface: both answers are right
        assert (exact is not None) == coal_inside, f"{x_W}: exact {exact}, coal {nearest} {coal_distances[nearest]}"
        if coal_inside and exact != owner_of[nearest]:
            # two owners contain the point (e.g. touching parts): both are right if both contain it
            assert any(coal_distances[n] <= 1e-9 for n in coal_distances if owner_of[n] == exact)
        agree_coal += 1
        if abs(coal_distances[nearest]) < PYBULLET_SURFACE_BAND:
            near_surface += 1
            near_surface_disagree += (pybullet_distance <= 0.0) != coal_inside
            continue
        assert (pybullet_distance <= 0.0) == coal_inside, (
            f"{x_W}: pybullet {pybullet_distance}, coal {coal_distances[nearest]}"
        )
        agree_pybullet += 1
    assert inside > n_points * 0.2 and n_points - inside > n_points * 0.2  # both answers are exercised
    assert agree_pybullet + near_surface >= agree_coal > n_points * 0.95
    print(
        f"{kind}: exact == coal on {agree_coal} points; pybullet agrees on all {agree_pybullet} points farther "
        f"than {PYBULLET_SURFACE_BAND * 1000:g} mm from a surface; of the {near_surface} nearer ones "
        f"{near_surface_disagree} differ"
    )


def test_margin_inflates_obstacles_by_the_euclidean_distance(saved):
    world = saved["pick_and_place"]
    table = world.bodies["table1"]
    top_z = world.surface_height("table1")
    far_edge_x = table.X_WB[0, 3] + table.primitives[0].size[0] / 2  # axis-aligned table, objects near the other edge
    beyond_edge = np.array([far_edge_x + 0.03, table.X_WB[1, 3], top_z + 0.04])  # 5 cm from the top's +x edge
    assert world.point_in_obstacle(beyond_edge) is None
    assert world.point_in_obstacle(beyond_edge, margin=0.049) is None
    assert world.point_in_obstacle(beyond_edge, margin=0.051) == "table1"


def test_point_queries_reject_bad_input_and_honour_exclusions(saved):
    world = saved["pick_and_place"]
    box = world.bodies["box1"]
    centre = box.X_WB[:3, 3]
    assert world.point_in_obstacle(centre) == "box1"
    assert world.point_in_obstacle(centre, include_objects=False) is None
    assert world.point_in_obstacle(centre, exclude=["box1"]) is None
    assert world.point_in_obstacle(centre, exclude=["box1/shape"]) is None
    for bad in ([np.nan, 0, 0], [0, 0], "abc", None):
        with pytest.raises(QueryError, match="3 finite numbers"):
            world.point_in_obstacle(bad)
    with pytest.raises(QueryError, match="margin"):
        world.point_in_obstacle(centre, margin=-0.1)
    with pytest.raises(QueryError, match="unknown names"):
        world.point_in_obstacle(centre, exclude=["nothing"])
    assert world.in_workspace([0.0, 0.0]) and world.in_workspace([0.0, 0.0, 1.0])
    assert not world.in_workspace(world.workspace_hi + 0.01)
    with pytest.raises(QueryError):
        world.in_workspace([np.inf, 0.0])


def test_save_load_round_trip_is_exact(saved, tmp_path):
    for world in saved.values():
        path = tmp_path / f"{world.name}.yaml"
        save_world(world, path)
        again = load_world(path)
        assert again == world
        assert again.fingerprint() == world.fingerprint()
        save_world(again, tmp_path / "twice.yaml")
        assert (tmp_path / "twice.yaml").read_text() == path.read_text()
        assert [g.name for g in again.collision_geometries()] == [g.name for g in world.collision_geometries()]
        for a, b in zip(again.collision_geometries(), world.collision_geometries()):
            np.testing.assert_array_equal(a.X_WG, b.X_WG)


def test_fingerprint_tracks_content_only(saved):
    world = saved["sorting"]
    assert world_from_dict(world.to_dict(), "another/source.yaml").fingerprint() == world.fingerprint()
    box = world.objects()[0]
    X_WB = box.X_WB.copy()
    X_WB[0, 3] += 0.001
    moved = world.with_object_pose(box.name, X_WB)
    assert moved.fingerprint() != world.fingerprint()
    assert moved.with_object_pose(box.name, box.X_WB).fingerprint() == world.fingerprint()
    data = world.to_dict()
    data["bodies"][1]["pose"]["xyz"][1] += 0.01  # a static table moves
    assert world_from_dict(data, "edited").fingerprint() != world.fingerprint()


def test_hand_written_yaml_keeps_on_as_a_word():
    world = load_world(BAD / "valid_control.yaml")
    assert world.goal[0] == ("on", "box1", "table1")


def test_rpy_conversion_round_trips_including_gimbal_lock():
    rng = np.random.default_rng(3)
    angles = [rng.uniform(-math.pi, math.pi, 3) for _ in range(200)]
    angles += [np.array([0.3, math.pi / 2, -0.2]), np.array([0.3, -math.pi / 2, 0.7])]
    for rpy in angles:
        R = rotation_from_rpy(rpy)
        np.testing.assert_allclose(rotation_from_rpy(rpy_from_rotation(R)), R, atol=1e-12)
    # the convention is URDF's fixed axes: R = Rz(yaw) Ry(pitch) Rx(roll), checked against pybullet
    for rpy in angles[:20]:
        R_pb = np.reshape(pybullet.getMatrixFromQuaternion(pybullet.getQuaternionFromEuler(rpy)), (3, 3))
        np.testing.assert_allclose(rotation_from_rpy(rpy), R_pb, atol=1e-6)


# ----------------------------------------------------------------------------- derived worlds and surfaces


def test_surface_heights_follow_the_file(saved):
    world = saved["pick_and_place"]
    spec = {b["name"]: b for b in world.to_dict()["bodies"]}
    assert world.surface_height("table1") == pytest.approx(spec["table1"]["size"][2])
    tray = spec["tray"]
    assert world.surface_height("tray") == pytest.approx(tray["pose"]["xyz"][2] + tray["wall_thickness"])
    assert tray["pose"]["xyz"][2] == pytest.approx(world.surface_height("table2"))
    clearing = saved["table_clearing"]
    cabinet = next(b for b in clearing.to_dict()["bodies"] if b["kind"] == "cabinet")
    drawer = cabinet["drawer"]
    assert clearing.surface_height("drawer") == pytest.approx(drawer["offset"][2] + drawer["wall_thickness"])
    assert clearing.surface_height("cabinet/step1") == pytest.approx(cabinet["steps"][1]["size"][2])
    for not_a_surface in ("box1", "cabinet", "nothing"):
        with pytest.raises(QueryError, match="no support surface"):
            world.surface_height(not_a_surface)


def test_with_drawer_opening_moves_exactly_the_drawer_along_its_axis(saved):
    closed = saved["table_clearing"]
    drawer = closed.drawers["drawer"]
    yaw = closed.to_dict()["bodies"][0]["pose"]["rpy"][2]
    np.testing.assert_allclose(drawer.axis_W, [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-12)
    opened = closed.with_drawer_opening("drawer", 0.2)
    before = {g.name: g.X_WG for g in closed.collision_geometries()}
    after = {g.name: g.X_WG for g in opened.collision_geometries()}
    assert before.keys() == after.keys()
    for name, X_WG in before.items():
        shift = 0.2 * drawer.axis_W if name.startswith("drawer/") else np.zeros(3)
        np.testing.assert_allclose(after[name][:3, 3], X_WG[:3, 3] + shift, atol=1e-12)
        np.testing.assert_allclose(after[name][:3, :3], X_WG[:3, :3], atol=1e-12)
    np.testing.assert_allclose(opened.knob_position("drawer"), closed.knob_position("drawer") + 0.2 * drawer.axis_W)
    assert opened.surface_height("drawer") == pytest.approx(closed.surface_height("drawer"))
    assert opened.drawers["drawer"].opening == 0.2 and closed.drawers["drawer"].opening == 0.0
    for bad in (-0.01, drawer.max_opening + 0.01, float("nan")):
        with pytest.raises(QueryError, match="opening must be in"):
            closed.with_drawer_opening("drawer", bad)
    with pytest.raises(QueryError, match="unknown drawer"):
        closed.with_drawer_opening("cabinet", 0.1)


def test_an_object_in_the_drawer_rides_along_and_others_stay(saved):
    world = saved["table_clearing"]
    drawer = world.drawers["drawer"]
    can = world.objects()[0]
    height = can.primitives[0].size[2] if can.primitives[0].shape == "box" else can.primitives[0].size[1]
    X_in = X_from_xyz_rpy(
        drawer.X_WD[:3, 3] + [0.0, 0.0, world.surface_height("drawer") - drawer.X_WD[2, 3] + height / 2]
    )
    loaded = world.with_object_pose(can.name, X_in)
    assert loaded.point_in_obstacle(X_in[:3, 3]) == can.name
    opened = loaded.with_drawer_opening("drawer", 0.25)
    np.testing.assert_allclose(opened.bodies[can.name].X_WB[:3, 3], X_in[:3, 3] + 0.25 * drawer.axis_W, atol=1e-9)
    untouched = world.with_drawer_opening("drawer", 0.25)
    np.testing.assert_allclose(untouched.bodies[can.name].X_WB, can.X_WB)


def test_with_object_pose_moves_only_that_object_and_checks_its_input(saved):
    world = saved["sorting"]
    box = world.objects()[1]
    X_WB = X_from_xyz_rpy([0.1, 0.2, 1.0], [0.0, 0.3, 1.0])
    moved = world.with_object_pose(box.name, X_WB)
    np.testing.assert_allclose(moved.bodies[box.name].X_WB, X_WB, atol=1e-12)
    geometry = next(g for g in moved.collision_geometries() if g.body == box.name)
    np.testing.assert_allclose(geometry.X_WG, X_WB @ box.primitives[0].X_BP, atol=1e-12)
    assert moved.point_in_obstacle([0.1, 0.2, 1.0]) == box.name
    assert world.bodies[box.name].X_WB[2, 3] != 1.0  # the original is unchanged
    with pytest.raises(QueryError, match="not a movable object"):
        world.with_object_pose("table1", X_WB)
    for bad in (np.eye(3), np.full((4, 4), np.nan), np.diag([2.0, 1.0, 1.0, 1.0])):
        with pytest.raises(QueryError, match="rigid transform"):
            world.with_object_pose(box.name, bad)


# ----------------------------------------------------------------------------- pybullet dynamics


def test_pybullet_drawer_joint_moves_the_drawer_link_and_stops_at_max_opening(saved, client):
    world = saved["table_clearing"]
    scene = load_into_pybullet(world, client)
    body_id, joint = scene.drawer_joint["drawer"]
    info = pybullet.getJointInfo(body_id, joint, physicsClientId=client)
    assert info[2] == pybullet.JOINT_PRISMATIC
    assert (info[8], info[9]) == pytest.approx((0.0, world.drawers["drawer"].max_opening))
    for opening in (0.0, 0.1, 0.27):
        pybullet.resetJointState(body_id, joint, opening, physicsClientId=client)
        position = pybullet.getLinkState(body_id, joint, computeForwardKinematics=True, physicsClientId=client)[4]
        np.testing.assert_allclose(
            position, world.with_drawer_opening("drawer", opening).drawers["drawer"].X_WD[:3, 3], atol=1e-5
        )
    # pulled hard past its travel, the drawer stops at max_opening
    pybullet.resetJointState(body_id, joint, 0.0, physicsClientId=client)
    pybullet.setGravity(0, 0, -9.81, physicsClientId=client)
    pybullet.setJointMotorControl2(
        body_id, joint, pybullet.VELOCITY_CONTROL, targetVelocity=0.5, force=50.0, physicsClientId=client
    )
    for _ in range(480):
        pybullet.stepSimulation(physicsClientId=client)
    opening = pybullet.getJointState(body_id, joint, physicsClientId=client)[0]
    assert world.drawers["drawer"].max_opening - 0.01 < opening < world.drawers["drawer"].max_opening + 0.005


@pytest.mark.parametrize("kind", KINDS)
def test_pybullet_objects_rest_where_the_file_puts_them(saved, client, kind):
    world = saved[kind]
    scene = load_into_pybullet(world, client)
    pybullet.setGravity(0, 0, -9.81, physicsClientId=client)
    for _ in range(240):
        pybullet.stepSimulation(physicsClientId=client)
    for body in world.objects():
        body_id = scene.body_ids[body.name]
        position, _ = pybullet.getBasePositionAndOrientation(body_id, physicsClientId=client)
        np.testing.assert_allclose(position, body.X_WB[:3, 3], atol=3e-3)
        dynamics = pybullet.getDynamicsInfo(body_id, -1, physicsClientId=client)
        assert dynamics[0] == pytest.approx(0.1) and dynamics[1] >= 1.0  # mass, lateral friction
    for body in world.static_bodies():
        assert pybullet.getDynamicsInfo(scene.body_ids[body.name], -1, physicsClientId=client)[0] == 0.0


def test_pybullet_colours_follow_the_palette(saved, client):
    world = saved["sorting"]
    scene = load_into_pybullet(world, client)
    for tray in world.trays():
        shapes = pybullet.getVisualShapeData(scene.body_ids[tray.name], physicsClientId=client)
        assert len(shapes) == len(tray.primitives)
        for shape in shapes:
            np.testing.assert_allclose(shape[7], PALETTE[tray.colour])


# ----------------------------------------------------------------------------- validation

BAD_FILES = [
    # file, body/owner named, field named, phrase
    ("missing_field", "body 'table1'", "field 'top_thickness'", "missing"),
    ("missing_name", "body #1", "field 'name'", "missing"),
    ("missing_workspace", None, "field 'workspace'", "missing"),
    ("unknown_field", "body 'box1'", "field 'colr'", "unknown field"),
    ("wrong_type", "body 'box1'", "field 'size'", "expected 3 positive numbers, got 'big'"),
    ("bool_number", "body 'box1'", "field 'size'", "expected 3 positive numbers"),
    ("negative_size", "body 'table1'", "field 'size'", "expected 3 positive numbers, got [-1.0, 2.0, 0.6]"),
    ("zero_radius", "body 'can1'", "field 'radius'", "expected a positive number"),
    ("nan_pose", "body 'box1'", "field 'pose.xyz'", "finite"),
    ("unknown_colour", "body 'box1'", "field 'colour'", "'pink'"),
    ("unknown_kind", "body 'table1'", "field 'kind'", "'sofa'"),
    ("unknown_shape", "body 'can1'", "field 'shape'", "'sphere'"),
    ("duplicate_name", "body 'box1'", "field 'name'", "duplicate"),
    ("goal_unknown_body", "goal[3]", "field 'goal'", "unknown body 'box9'"),
    ("outside_workspace", "body 'table1'", "field 'pose'", "outside the workspace"),
    ("overlap_static", "body 'table2'", "field 'pose'", "penetrates 'table1/top'"),
    ("overlap_objects", "body 'box2'", "field 'pose'", "penetrates 'box1/shape'"),
    ("object_in_table", "body 'box1'", "field 'pose'", "by 20.0 mm"),
    ("drawer_opening", "body 'cabinet'", "field 'drawer.opening'", "max_opening"),
    ("drawer_blocked", "body 'cabinet'", "field 'drawer.max_opening'", "penetrates 'wall1/panel'"),
    ("region_outside", "region 'above_table1'", "field 'max'", "not inside the workspace"),
]


def test_the_control_fixture_is_valid():
    world = load_world(BAD / "valid_control.yaml")  # each bad file is this one with a single defect
    assert set(world.bodies) == {"table1", "box1", "can1", "cabinet"}


@pytest.mark.parametrize(("name", "owner", "field", "phrase"), BAD_FILES, ids=[case[0] for case in BAD_FILES])
def test_malformed_file_is_rejected_naming_file_body_and_field(name, owner, field, phrase):
    path = BAD / f"{name}.yaml"
    with pytest.raises(ConfigError) as caught:
        load_world(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ")
    for part in (owner, field, phrase):
        if part is not None:
            assert part in message, message


def test_every_fixture_is_covered():
    assert {p.stem for p in BAD.glob("*.yaml")} == {case[0] for case in BAD_FILES} | {"valid_control", "not_yaml"}


def test_unreadable_files_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_world(BAD / "not_yaml.yaml")
    with pytest.raises(ConfigError, match="cannot read"):
        load_world(tmp_path / "absent.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_world(tmp_path / "list.yaml")


def test_resting_contact_is_allowed_but_interpenetration_beyond_1mm_is_not():
    data = load_world(BAD / "valid_control.yaml").to_dict()
    box = next(b for b in data["bodies"] if b["name"] == "box1")
    resting_z = box["pose"]["xyz"][2]  # table top 0.6 + half the 0.1 m box
    for sink, accepted in ((0.0, True), (0.0009, True), (0.002, False)):
        box["pose"]["xyz"][2] = resting_z - sink
        if accepted:
            world_from_dict(data, "contact")
        else:
            with pytest.raises(ConfigError, match="body 'box1': field 'pose': .*penetrates 'table1/top'"):
                world_from_dict(data, "contact")


def test_a_wall_stands_on_the_floor_up_to_its_height():
    data = load_world(BAD / "valid_control.yaml").to_dict()
    data["bodies"].append(
        {
            "name": "wall1",
            "kind": "wall",
            "pose": {"xyz": [0.0, -1.5, 0.0], "rpy": [0.0, 0.0, 0.3]},
            "size": [2.0, 0.1, 1.2],
            "colour": "white",
        }
    )
    world = world_from_dict(data, "with a wall")
    assert world.point_in_obstacle([0.0, -1.5, 1.19]) == "wall1"
    assert world.point_in_obstacle([0.0, -1.5, 1.21]) is None
    wall_normal = np.array([-math.sin(0.3), math.cos(0.3), 0.0])  # the yawed wall is 0.1 m thick
    assert world.point_in_obstacle(np.array([0.0, -1.5, 0.5]) + 0.049 * wall_normal) == "wall1"
    assert world.point_in_obstacle(np.array([0.0, -1.5, 0.5]) + 0.051 * wall_normal) is None
    assert [b.name for b in world.static_bodies()] == ["table1", "cabinet", "wall1"]


# ----------------------------------------------------------------------------- generators


def _floor_footprints(world: World) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """xy bounding boxes of furniture standing on the floor (tables, walls, cabinets), drawers fully open."""
    opened = world
    for drawer in world.drawers.values():
        opened = opened.with_drawer_opening(drawer.name, drawer.max_opening)
    boxes: dict[str, list[np.ndarray]] = {}
    for geometry in opened.collision_geometries(include_objects=False):
        owner = world.drawers[geometry.body].cabinet if geometry.body in world.drawers else geometry.body
        if owner in world.bodies and world.bodies[owner].kind in ("table", "wall", "cabinet"):
            size = geometry.primitive.size
            box = np.array(size) if geometry.primitive.shape == "box" else np.array([2 * size[0], 2 * size[0], size[1]])
            half = np.abs(geometry.X_WG[:3, :3]) @ (box / 2)  # a cylinder's bounding box is enough here
            boxes.setdefault(owner, []).extend([geometry.X_WG[:2, 3] - half[:2], geometry.X_WG[:2, 3] + half[:2]])
    return {owner: (np.min(points, axis=0), np.max(points, axis=0)) for owner, points in boxes.items()}


def _gap(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> float:
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(a[0] - b[1], b[0] - a[1]))))


def _check_common_layout(world: World) -> None:
    footprints = _floor_footprints(world)
    names = list(footprints)
    for i, a in enumerate(names):
        lo, hi = footprints[a]
        assert min(*(lo - world.workspace_lo[:2]), *(world.workspace_hi[:2] - hi)) >= scenes.CORRIDOR - 1e-9
        for b in names[i + 1 :]:
            assert _gap(footprints[a], footprints[b]) >= scenes.CORRIDOR - 1e-9, (a, b)
    # the base footprint at the start is clear of everything, drawers included at full opening
    opened = world
    for drawer in world.drawers.values():
        opened = opened.with_drawer_opening(drawer.name, drawer.max_opening)
    x, y, _ = world.robot_start
    base = coal.Cylinder(scenes.BASE_FOOTPRINT_RADIUS, 1.5)
    for geometry in opened.collision_geometries():
        distance = coal.distance(
            base,
            coal.Transform3s(np.eye(3), np.array([x, y, 0.75])),
            geometry.geometry,
            coal.Transform3s(geometry.X_WG[:3, :3], geometry.X_WG[:3, 3]),
            coal.DistanceRequest(),
            coal.DistanceResult(),
        )
        assert distance > 0.05, geometry.name
    for region in world.regions:
        assert np.all(region.lo >= world.workspace_lo) and np.all(region.hi <= world.workspace_hi)
    for body in world.objects():
        assert world.in_workspace(body.X_WB[:3, 3])


def _resting_height(body) -> float:
    primitive = body.primitives[0]
    return primitive.size[2] / 2 if primitive.shape == "box" else primitive.size[1] / 2


def _check_objects_apart(world: World) -> None:
    centres = [b.X_WB[:2, 3] for b in world.objects()]
    for i, a in enumerate(centres):
        for b in centres[i + 1 :]:
            assert np.linalg.norm(a - b) >= scenes.OBJECT_SPACING - 1e-9


@pytest.mark.parametrize("kind", KINDS)
def test_generators_are_reproducible_from_the_seed(kind):
    assert scenes.generate(kind, 11).to_dict() == scenes.generate(kind, 11).to_dict()
    assert scenes.generate(kind, 11).to_dict() != scenes.generate(kind, 12).to_dict()


def test_reachable_sides_of_a_table():
    world = load_world(BAD / "valid_control.yaml")
    table = world.bodies["table1"]  # 0.6 x 1.2 top centred at (1.1, 0), axis-aligned, top at 0.6
    assert scenes.reachable_sides(table, [0.85, 0.0, 0.65]) == ()  # 0.05 inside the -x edge: too close to it
    assert scenes.reachable_sides(table, [0.87, 0.0, 0.65]) == ("-x",)
    assert scenes.reachable_sides(table, [0.79, 0.0, 0.65]) == ()  # off the table
    assert scenes.reachable_sides(table, [1.1, 0.0, 0.65]) == ("+x", "-x")  # 0.3 from both long edges
    assert scenes.reachable_sides(table, [1.0, 0.5, 0.65]) == ("-x", "+y")
    assert scenes.facing_side(table, [0.0, 0.0]) == "-x"
    assert scenes.facing_side(table, [1.1, -2.0]) == "-y"


def test_100_pick_and_place_scenes_are_valid():
    for seed in range(100):
        world = scenes.generate_pick_and_place(seed)
        _check_common_layout(world)
        _check_objects_apart(world)
        (table,) = [b for b in world.tables() if b.name == "table1"]
        side = scenes.facing_side(table, world.robot_start[:2])
        assert len(world.objects()) == 3
        for body in world.objects():
            assert side in scenes.reachable_sides(table, body.X_WB[:3, 3])
            assert body.X_WB[2, 3] - _resting_height(body) == pytest.approx(world.surface_height("table1"), abs=1e-6)
        assert set(world.goal) == {("on", b.name, "tray") for b in world.objects()}
    assert len(scenes.generate_pick_and_place(5, n_objects=5).objects()) == 5


def test_100_sorting_scenes_are_valid_and_need_driving_around():
    n_colours_seen = set()
    for seed in range(100):
        world = scenes.generate_sorting(seed)
        _check_common_layout(world)
        _check_objects_apart(world)
        table = world.bodies["table1"]
        start_side = scenes.facing_side(table, world.robot_start[:2])
        sides = {b.name: scenes.reachable_sides(table, b.X_WB[:3, 3]) for b in world.objects()}
        assert all(sides.values()), sides  # every object reachable from some side
        assert any(start_side not in s for s in sides.values()), sides  # some must be fetched from another side
        for body in world.objects():
            assert body.X_WB[2, 3] - _resting_height(body) == pytest.approx(world.surface_height("table1"), abs=1e-6)
        trays = {t.name: t for t in world.trays()}
        assert {t.colour for t in trays.values()} == {b.colour for b in world.objects()}
        assert len(trays) == len({t.colour for t in trays.values()})
        assert len(world.goal) == len(world.objects())
        for predicate, obj, tray in world.goal:
            assert predicate == "on" and trays[tray].colour == world.bodies[obj].colour
        n_colours_seen.add(len(trays))
    assert n_colours_seen == {2, 3, 4}
    assert len(scenes.generate_sorting(1, n_colours=2, n_objects=4).objects()) == 4


def test_100_table_clearing_scenes_are_valid():
    for seed in range(100):
        world = scenes.generate_table_clearing(seed, n_objects=1 + seed % scenes.MAX_DRAWER_OBJECTS)
        _check_common_layout(world)
        _check_objects_apart(world)
        cabinet = next(b for b in world.to_dict()["bodies"] if b["kind"] == "cabinet")
        stairs = cabinet["steps"][1:]  # steps[0] is the plinth under the drawer housing
        assert 2 <= len(stairs) <= 3
        assert all(0.3 <= s["size"][2] <= 0.9 for s in stairs)
        assert [s["size"][2] for s in stairs] == sorted(s["size"][2] for s in stairs)
        step_tops = [world.surface_height(f"cabinet/step{i + 1}") for i in range(len(stairs))]
        for body in world.objects():
            bottom = body.X_WB[2, 3] - _resting_height(body)
            assert min(abs(bottom - top) for top in step_tops) < 1e-6
            assert world.point_in_obstacle(body.X_WB[:3, 3] - [0, 0, _resting_height(body) + 0.002]) == "cabinet"
            # the open drawer leaves room for the fingers beside it (seed 1 once put a box 8.1 cm from its side)
            drawer_v, drawer_width = cabinet["drawer"]["offset"][1], cabinet["drawer"]["size"][0]
            cabinet_v = -(body.X_WB[1, 3] - cabinet["pose"]["xyz"][1])  # the cabinet is turned by pi
            assert abs(cabinet_v - drawer_v) - drawer_width / 2 >= scenes.DRAWER_SIDE_GAP - 1e-9
        drawer = world.drawers["drawer"]
        assert drawer.opening == 0.0
        assert 0.3 <= world.knob_position("drawer")[2] <= 0.6
        assert set(world.goal) == {("in", b.name, "drawer") for b in world.objects()} | {("closed", "drawer")}
        # the robot at the start faces the drawer front
        assert np.dot(drawer.axis_W[:2], np.array(world.robot_start[:2]) - drawer.X_WD0[:2, 3]) > 0


def test_generate_dispatches_and_rejects_bad_requests():
    assert scenes.generate("sorting", 3) == scenes.generate_sorting(3)
    with pytest.raises(ConfigError, match="valid: pick_and_place, sorting, table_clearing"):
        scenes.generate("juggling", 0)
    with pytest.raises(ConfigError, match="seed"):
        scenes.generate("sorting", -1)
    with pytest.raises(ConfigError, match="n_colours must be an integer in 2..4"):
        scenes.generate("sorting", 0, n_colours=5)
    with pytest.raises(ConfigError, match="n_objects"):
        scenes.generate("sorting", 0, n_colours=3, n_objects=2)
    with pytest.raises(ConfigError, match="n_objects must be an integer in 1..3"):
        scenes.generate("table_clearing", 0, n_objects=4)
    with pytest.raises(ConfigError, match="n_objects must be an integer in 2..8"):
        scenes.generate("sorting", 0, n_colours=2, n_objects=9)
    with pytest.raises(ConfigError, match="n_objects must be an integer in 1..8"):
        scenes.generate("pick_and_place", 0, n_objects=9)


def _grid_spots(tray) -> int:
    """Objects a tray floor holds on a square grid OBJECT_SPACING apart, each footprint (any yaw) inside the walls."""
    floor = tray.primitives[0].size[0] - 2 * scenes.TRAY_WALL
    usable = floor - math.hypot(*scenes.OBJECT_BOX[:2])
    return (math.floor(usable / scenes.OBJECT_SPACING + 1e-9) + 1) ** 2 if usable >= 0 else 0


def _footprint(body) -> tuple[np.ndarray, np.ndarray]:
    half = np.array(body.primitives[0].size[:2]) / 2
    return body.X_WB[:2, 3] - half, body.X_WB[:2, 3] + half


@pytest.mark.parametrize("n_objects", range(2, scenes.MAX_OBJECTS + 1))
def test_sorting_and_pick_and_place_scale_to_eight_objects_on_trays_that_hold_them(n_objects):
    for seed in range(10):
        n_colours = min(2 + seed % 3, n_objects)
        for world in (
            scenes.generate_sorting(seed, n_colours, n_objects),
            scenes.generate_pick_and_place(seed, n_objects),
        ):
            _check_common_layout(world)
            _check_objects_apart(world)
            assert len(world.objects()) == len(world.goal) == n_objects
            table1, table2 = world.bodies["table1"], world.bodies["table2"]
            assert all(scenes.reachable_sides(table1, b.X_WB[:3, 3]) for b in world.objects())
            top_lo, top_hi = _footprint(table2)  # the generators' tables stand unrotated
            bounds = [_footprint(tray) for tray in world.trays()]
            for tray, (lo, hi) in zip(world.trays(), bounds):
                wanted = sum(1 for _, _, target in world.goal if target == tray.name)
                assert wanted >= 1 and _grid_spots(tray) >= wanted, (world.source, tray.name, wanted)
                assert np.all(lo >= top_lo - 1e-9) and np.all(hi <= top_hi + 1e-9), (world.source, tray.name)
                # the tray's near edge stays within the hand's reach from table2's edge facing the robot
                assert min(lo[1] - top_lo[1], top_hi[1] - hi[1]) <= scenes.REACH_FROM_EDGE
            for i, (lo_a, hi_a) in enumerate(bounds):
                for lo_b, hi_b in bounds[i + 1 :]:
                    assert np.any(hi_a < lo_b) or np.any(hi_b < lo_a), world.source  # trays do not overlap


# ----------------------------------------------------------------------------- plotting


def test_top_down_plot_paints_bodies_in_their_colours(saved):
    world = saved["sorting"]
    figure = Figure(figsize=(6, 6), dpi=100)
    canvas = FigureCanvasAgg(figure)
    ax = figure.add_subplot()
    plot_world_top_down(ax, world, robot_xy_yaw=(-0.8, 0.0, 0.0))
    canvas.draw()
    pixels = np.asarray(canvas.buffer_rgba())[..., :3] / 255.0
    height = pixels.shape[0]

    def colour_at(x: float, y: float) -> np.ndarray:
        px, py = ax.transData.transform((x, y))
        return pixels[height - int(round(py)), int(round(px))]

    for tray in world.trays():
        centre = tray.X_WB[:2, 3] + [0.0, 0.06]  # clear of the label
        np.testing.assert_allclose(colour_at(*centre), PALETTE[tray.colour][:3], atol=0.02)
    table = world.bodies["table1"]
    np.testing.assert_allclose(colour_at(*(table.X_WB[:2, 3] + [0.0, -0.15])), PALETTE["grey"][:3], atol=0.02)
    np.testing.assert_allclose(colour_at(-0.8, 0.1), [0.85, 0.85, 0.85], atol=0.02)  # the robot disc
    empty = world.workspace_lo[:2] + 0.23  # off the grid lines
    np.testing.assert_allclose(colour_at(*empty), [1.0, 1.0, 1.0], atol=0.02)


def test_save_top_down_writes_a_png_and_calls_extra(saved, tmp_path):
    calls = []
    path = tmp_path / "clearing.png"
    world = saved["table_clearing"]
    save_top_down(world, path, title="clearing", extra=calls.append)
    assert len(calls) == 1
    assert len(calls[0].patches) >= len(world.collision_geometries())  # extra gets the axes the world is drawn on
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
