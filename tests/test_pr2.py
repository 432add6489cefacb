"""The PR2 from its configuration alone: self-collision from its SRDF, the reachability graph and grasp points in
front of it, and the pybullet stand-in loading its meshes through the config's package search path."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from robot_helpers import PR2_CONFIG, geometry_links, random_configuration, write_robot_config

from rlgp_core.errors import ConfigError
from rlgp_core.robot_model import RobotModel, load_robot


@pytest.fixture(scope="module")
def pr2() -> RobotModel:
    return load_robot(PR2_CONFIG)


def srdf_entries(path: Path) -> set[frozenset[str]]:
    """The SRDF's <disable_collisions> link pairs, parsed here independently of the robot model."""
    return {
        frozenset((entry.attrib["link1"], entry.attrib["link2"]))
        for entry in ET.parse(path).getroot().findall("disable_collisions")
    }


def write_pr2_config(directory: Path, **changes) -> Path:
    """pr2.yaml with some fields replaced (None deletes one)."""
    return write_robot_config(PR2_CONFIG, directory, **changes)


# ----- self-collision from the SRDF --------------------------------------------------------------------------------
def test_pr2_reads_every_disable_collisions_entry_of_its_srdf(pr2):
    assert pr2.config.srdf_path is not None and pr2.config.srdf_path.name == "pr2.srdf"
    entries = srdf_entries(pr2.config.srdf_path)
    assert len(entries) > 1000
    assert {frozenset(pair) for pair in pr2.srdf_pairs} == entries
    assert entries <= pr2.allowed_link_pairs()


def test_pr2_start_pose_is_collision_free_and_random_poses_mostly_are(pr2):
    checker = pr2.collision_checker()
    assert checker.colliding_pairs(pr2.home) == []
    assert checker.min_distance(pr2.home)[0] > 0.05
    rng = np.random.default_rng(5)
    free = np.mean([not checker.in_collision(random_configuration(pr2, rng)) for _ in range(200)])
    print(f"PR2: {free:.0%} of 200 random poses collision-free")
    assert free > 0.7  # the rest are the arm really touching the base or the other shoulder


def test_pr2_checked_pairs_are_those_pinocchio_keeps_after_remove_collision_pairs(pr2):
    """pinocchio's own SRDF reader as the independent implementation."""
    geometry_model = pr2.geometry_model.copy()
    geometry_model.addAllCollisionPairs()
    pin.removeCollisionPairs(pr2.model, geometry_model, str(pr2.config.srdf_path))
    names = [obj.name for obj in geometry_model.geometryObjects]
    expected = {frozenset((names[p.first], names[p.second])) for p in geometry_model.collisionPairs}
    checker = pr2.collision_checker()
    ours = {
        frozenset((checker._names[p.first], checker._names[p.second])) for p in checker.geometry_model.collisionPairs
    }
    assert ours == expected


def test_ignore_collision_pairs_add_to_the_srdf(tmp_path):
    """An SRDF without the shoulder/upper-arm and finger-tip entries: the start pose collides on those pairs only
    (the right arm's at least; the tucked left arm's shoulder clears), and naming them in ignore_collision_pairs
    makes it free again."""
    removed = [
        ("l_shoulder_pan_link", "l_upper_arm_link"),
        ("r_shoulder_pan_link", "r_upper_arm_link"),
        ("l_gripper_l_finger_tip_link", "l_gripper_r_finger_tip_link"),
        ("r_gripper_l_finger_tip_link", "r_gripper_r_finger_tip_link"),
    ]
    source = load_robot(PR2_CONFIG).config.srdf_path
    tree = ET.parse(source)
    for entry in list(tree.getroot().findall("disable_collisions")):
        if frozenset((entry.get("link1"), entry.get("link2"))) in {frozenset(p) for p in removed}:
            tree.getroot().remove(entry)
    tree.write(tmp_path / "partial.srdf")
    partial = load_robot(write_pr2_config(tmp_path, srdf=str(tmp_path / "partial.srdf")))
    links = geometry_links(partial)
    colliding = {
        frozenset(links[g] for g in pair) for pair in partial.collision_checker().colliding_pairs(partial.home)
    }
    assert frozenset(removed[1]) in colliding and colliding <= {frozenset(p) for p in removed}
    fixed = load_robot(
        write_pr2_config(
            tmp_path, srdf=str(tmp_path / "partial.srdf"), ignore_collision_pairs=[list(p) for p in removed]
        )
    )
    assert not fixed.collision_checker().in_collision(fixed.home)


def test_without_an_srdf_the_pr2_start_pose_collides(tmp_path):
    bare = load_robot(write_pr2_config(tmp_path, srdf=None))
    assert bare.srdf_pairs == ()
    assert bare.collision_checker().in_collision(bare.home)


@pytest.mark.parametrize(
    "content, named",
    [
        pytest.param(None, "file not found", id="missing-file"),
        pytest.param("<robot name='pr2'><disable_collisions link1='a'", "not valid XML: line 1", id="malformed-xml"),
        pytest.param(
            "<robot name='pr2'><disable_collisions link1='base_link' link2='wing_link' reason='x'/></robot>",
            "wing_link",
            id="unknown-link",
        ),
        pytest.param(
            "<robot name='pr2'><disable_collisions link1='base_link'/></robot>",
            "needs both link1 and link2",
            id="entry-without-link2",
        ),
        pytest.param("<urdf name='pr2'/>", "not an SRDF", id="wrong-root"),
        pytest.param("<robot>\x00</robot>", "NUL", id="binary"),
    ],
)
def test_bad_srdf_raises_config_error_naming_file_and_problem(tmp_path, content, named):
    srdf = tmp_path / "bad.srdf"
    if content is not None:
        srdf.write_text(content)
    config = write_pr2_config(tmp_path, srdf=str(srdf))
    with pytest.raises(ConfigError, match=named) as error:
        load_robot(config)
    assert str(srdf) in str(error.value) and str(config) in str(error.value)
    assert len(str(error.value)) <= 500


def test_srdf_must_be_a_path(tmp_path):
    with pytest.raises(ConfigError, match="field 'srdf'"):
        load_robot(write_pr2_config(tmp_path, srdf=["pr2.srdf"]))


# ----- the gripper ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("width", [0.02, 0.05, 0.08])
def test_pr2_fingertips_close_on_an_object_of_the_width_asked(pr2, width):
    """The PR2's fingers turn (r_gripper_l_finger_joint, radians), so the gap comes from its fingertip meshes. Checked
    independently against a slab of that width across the hand frame's y: at gripper_for_gap(width) each fingertip
    touches it, 5 mm wider each is 2.5 mm off it. Before, the joint value was taken for the gap (0.548 rad open read
    as 0.548 m, a 5 cm box held at 0.05 rad, the fingertips 2 cm inside it)."""
    import coal

    from rlgp_planner.grasp_geometry import finger_gap, gripper_for_gap

    assert 0.08 < finger_gap(pr2, pr2.config.gripper_open) < 0.1
    geometry_model = pr2.geometry_model
    tips = [k for k, o in enumerate(geometry_model.geometryObjects) if "finger_tip" in o.name and o.name[0] == "r"]
    assert len(tips) == 2
    X_WE = pr2.frame_pose(pr2.home)
    data, geometry_data = pr2.new_data(), pin.GeometryData(geometry_model)

    def tip_distances(gripper: float, slab_width: float) -> list[float]:
        pin.updateGeometryPlacements(
            pr2.model, data, geometry_model, geometry_data, pr2.full_configuration(pr2.home, gripper)
        )
        slab = coal.Box(0.5, slab_width, 0.5)
        return [
            coal.distance(
                geometry_model.geometryObjects[k].geometry,
                coal.Transform3s(geometry_data.oMg[k].rotation, geometry_data.oMg[k].translation),
                slab,
                coal.Transform3s(X_WE[:3, :3], X_WE[:3, 3]),
                coal.DistanceRequest(),
                coal.DistanceResult(),
            )
            for k in tips
        ]

    gripper = gripper_for_gap(pr2, width)
    assert pr2.config.gripper_closed < gripper < pr2.config.gripper_open
    assert finger_gap(pr2, gripper) == pytest.approx(width, abs=1e-6)
    assert np.allclose(tip_distances(gripper, width - 2e-4), 1e-4, atol=6e-4)
    assert np.allclose(tip_distances(gripper_for_gap(pr2, width + 0.005), width), 0.0025, atol=6e-4)


def test_palm_face_is_where_a_slab_across_the_approach_first_touches_the_palm(pr2):
    """Checked by coal: a wide slab across the hand frame's z, its face at palm_face + 1 cm, is 1 cm from the
    palm (the PR2's hand frame is at the wrist: 0.125 m). The fingers, open, reach past it and are left out."""
    import coal

    from rlgp_planner.grasp_geometry import palm_face

    face = palm_face(pr2)
    assert 0.1 < face < 0.15
    geometry_model = pr2.geometry_model
    data, geometry_data = pr2.new_data(), pin.GeometryData(geometry_model)
    pin.updateGeometryPlacements(
        pr2.model, data, geometry_model, geometry_data, pr2.full_configuration(pr2.home, pr2.config.gripper_open)
    )
    X_WE = pr2.frame_pose(pr2.home)
    X_ES = np.eye(4)
    X_ES[2, 3] = face + 0.01 + 0.05  # the slab's centre: its near face 1 cm beyond the palm face
    X_WS = X_WE @ X_ES
    palm = next(k for k, o in enumerate(geometry_model.geometryObjects) if o.name.startswith("r_gripper_palm_link"))
    distance = coal.distance(
        geometry_model.geometryObjects[palm].geometry,
        coal.Transform3s(geometry_data.oMg[palm].rotation, geometry_data.oMg[palm].translation),
        coal.Box(0.5, 0.5, 0.1),
        coal.Transform3s(X_WS[:3, :3], X_WS[:3, 3]),
        coal.DistanceRequest(),
        coal.DistanceResult(),
    )
    assert distance == pytest.approx(0.01, abs=5e-4)


@pytest.mark.parametrize(
    "value, named",
    [
        ({"hand_overshoot": 0.0}, "in (0, 0.5)"),
        ({"arm_overshoot": "coarse"}, "needs numbers"),
        ({"arm": 0.1}, "must be a mapping of hand_overshoot"),
        ([0.1], "must be a mapping"),
    ],
)
def test_bad_collision_spheres_raise_config_error_naming_the_field(tmp_path, value, named):
    with pytest.raises(ConfigError, match="collision_spheres") as error:
        load_robot(write_pr2_config(tmp_path, collision_spheres=value))
    assert named in str(error.value)


def test_the_pr2_collision_model_takes_its_overshoots_from_its_config(pr2):
    """pr2.yaml's collision_spheres: no sphere reaches farther beyond its geometry than the hand's or the arm's
    overshoot says (the HSR's defaults gave the PR2 185 spheres and 90 discs)."""
    from rlgp_planner.collision_model import CollisionModel, hand_links

    hand, arm, planar = pr2.config.sphere_overshoot
    assert (hand, arm, planar) == (0.03, 0.10, 0.08)
    model = CollisionModel(pr2)
    in_hand = {s.geometry for s in model.spheres.spheres if s.link in hand_links(pr2)}
    assert in_hand and len(in_hand) < len(model.spheres.overshoot)
    for geometry, overshoot in model.spheres.overshoot.items():
        assert overshoot <= (hand if geometry in in_hand else arm) + 1e-9, geometry
    assert len(model.spheres.spheres) < 100 and len(model.planar) < 40


# ----- reachability ------------------------------------------------------------------------------------------------
WORLD = Path(__file__).resolve().parents[1] / "ros_ws/src/rlgp_description/config/worlds/pick_and_place.yaml"


def test_ik_descent_does_not_stall_on_a_joint_at_its_limit(pr2):
    """From the home posture a point at table height pushes the torso onto its lower stop; the descent then goes
    on with the other joints (it used to stop 3-6 cm short, the torso's clipped steps lost each iteration)."""
    from rlgp_reachability_srv.ik import WholeBodyIk

    ik = WholeBodyIk(pr2, pr2.collision_checker(), lambda x: None)
    torso = pr2.joint_names.index("torso_lift_joint")
    for target in ([0.55, -0.19, 0.86], [0.6, -0.3, 0.8], [0.5, -0.1, 0.9]):
        q, error = ik.descend(pr2.home.copy(), np.array(target))
        assert error < ik.params.position_tolerance, target
        assert q[torso] == pytest.approx(pr2.lower[torso])
        assert pr2.within_limits(q)


@pytest.fixture(scope="module")
def pr2_graph(pr2):
    import time

    from rlgp_core.world import load_world
    from rlgp_reachability_srv.reachability_graph import GraphParams, ReachabilityGraph
    from rlgp_reachability_srv.robot_geometry import RobotGraphGeometry

    world = load_world(WORLD)
    started = time.perf_counter()
    graph = ReachabilityGraph(RobotGraphGeometry(pr2, world), GraphParams(n_nodes=200, seed=0))
    report = graph.build()
    print(f"PR2 graph in {world.name}: 200 nodes in {time.perf_counter() - started:.1f} s ({report.attempts} samples)")
    return world, graph


def test_pr2_graph_builds_and_reaches_grasp_points_on_the_table_in_front_of_it(pr2, pr2_graph):
    from rlgp_core.errors import QueryError

    world, graph = pr2_graph
    standoff = pr2.config.grasp_depth  # the palm above a top-grasped object's centre
    assert standoff == 0.18
    assert graph.stats().nodes == 200
    assert graph.stats().build.attempts < 400  # most samples validate (it took 20000 without the SRDF)
    hand = pr2.ee_position(pr2.home)
    table = world.bodies["table1"]
    top = world.surface_height("table1")
    centre, half = table.X_WB[:3, 3], np.array(table.primitives[0].size[:2]) / 2 - 0.05
    points = [
        np.array([centre[0] + dx, centre[1] + dy, top + 0.05 + standoff])
        for dx in np.linspace(-half[0], half[0], 4)
        for dy in np.linspace(-half[1], half[1], 5)
    ]
    points += [body.X_WB[:3, 3] + [0, 0, 0.05 + standoff] for body in world.objects()]  # the three boxes
    reached = 0
    for point in points:
        try:
            result = graph.query(hand, point)
        except QueryError:
            continue
        reached += 1
        q = result.configurations[-1]
        assert np.linalg.norm(pr2.ee_position(q) - point) < 3e-3
        assert not graph.geometry.checker.in_collision(q)
    print(f"PR2: {reached} of {len(points)} grasp points on table1 reachable")
    assert reached == len(points)


# ----- the pybullet stand-in ---------------------------------------------------------------------------------------
def test_mesh_paths_resolve_through_the_package_dirs_and_a_missing_mesh_is_named(pr2, tmp_path):
    from rlgp_core.robot_model import resolve_mesh_paths

    text = pr2.urdf_text_for_loading_elsewhere()
    meshes = [m.get("filename") for m in ET.fromstring(text).iter("mesh")]
    assert len(meshes) > 20 and all(Path(m).is_absolute() and Path(m).is_file() for m in meshes)
    assert not any(
        Path(m).is_absolute() for m in (e.get("filename") for e in ET.fromstring(pr2.urdf_text).iter("mesh"))
    )
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "a.stl").write_text("solid a\nendsolid a\n")
    relative = (
        "<robot name='r'><link name='a'><collision><geometry><mesh filename='meshes/a.stl'/></geometry>"
        "</collision></link></robot>"
    )
    assert str(tmp_path / "meshes" / "a.stl") in resolve_mesh_paths(relative, tmp_path, ())
    with pytest.raises(ConfigError, match="mesh 'package://nowhere/b.stl' not found"):
        resolve_mesh_paths(relative.replace("meshes/a.stl", "package://nowhere/b.stl"), tmp_path, (tmp_path,))


def test_pr2_loads_in_the_simulator_and_follows_a_joint_trajectory(pr2):
    from rlgp_bringup_scripts.sim_robot import SimRobot
    from rlgp_core.world import load_world

    world = load_world(WORLD)
    config = pr2.config
    with SimRobot(pr2, world) as sim:
        assert sim.finger_joints == ("r_gripper_l_finger_tip_joint", "r_gripper_r_finger_tip_joint")
        state = sim.state()
        np.testing.assert_allclose(
            [state.joint_positions[n] for n in pr2.joint_names], [*world.robot_start, *pr2.home[3:]], atol=1e-3
        )
        arm_goal = pr2.home[3:].copy()
        # torso up 3 cm (its URDF velocity limit is 13 mm/s), shoulder pan, lift and upper-arm roll
        arm_goal[:4] += (0.03, -0.3, -0.2, 0.4)
        middle = (pr2.home[3:] + arm_goal) / 2
        sim.command("arm", config.arm_joints, [1.5, 3.0], [middle, arm_goal])
        sim.command("base", config.base_joints, [3.0], [[-0.3, 0.2, 0.5]])
        sim.command("gripper", (config.gripper_joint,), [1.0], [[0.2]])
        sim.run(4.0)
        state = sim.state()
        np.testing.assert_allclose([state.joint_positions[n] for n in config.arm_joints], arm_goal, atol=0.01)
        np.testing.assert_allclose([state.joint_positions[n] for n in config.base_joints], [-0.3, 0.2, 0.5], atol=0.01)
        assert state.joint_positions[config.gripper_joint] == pytest.approx(0.2, abs=0.02)
        # the simulated palm is where pinocchio puts it for the measured joints
        q = np.array([state.joint_positions[n] for n in pr2.joint_names])
        X_WP = sim._link_frame_pose(sim.body, sim.palm_link)
        np.testing.assert_allclose(X_WP[:3, 3], pr2.frame_pose(q)[:3, 3], atol=5e-3)
        assert state.contact_events == 0
