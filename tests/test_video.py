"""The GIF of an executed plan (rlgp_bringup_scripts/video.py): frames at a fixed rate of simulated time, the planned
base path drawn on the floor, and the plan message's joints put in the robot's order."""

from __future__ import annotations

import imageio.v2 as imageio
import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from PIL import Image
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from rlgp_bringup_scripts.paths import config_dir
from rlgp_bringup_scripts.video import PATH_COLOUR, message_trajectory, path_dots, record_video
from rlgp_core.errors import QueryError
from rlgp_core.world import load_world
from rlgp_planner.trajectory import Trajectory


def test_path_dots_are_evenly_spaced_along_the_polyline():
    dots = path_dots(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.5]]), spacing=0.1)
    steps = np.linalg.norm(np.diff(dots, axis=0), axis=1)
    assert len(dots) == 16 and np.allclose(dots[[0, -1]], [[0.0, 0.0], [1.0, 0.5]])
    assert np.allclose(steps, 0.1) or np.allclose(steps[steps > 0.05].mean(), 0.1, atol=0.01)


def test_a_plan_message_becomes_a_trajectory_in_the_robot_s_joint_order(robot):
    names = [robot.config.gripper_joint, *reversed(robot.joint_names)]
    rows = [[0.5, *np.arange(robot.nq, 0, -1) * 0.1], [0.0, *np.arange(robot.nq, 0, -1) * 0.2]]
    message = JointTrajectory(joint_names=names, points=[
        JointTrajectoryPoint(positions=row, time_from_start=Duration(sec=k, nanosec=500_000_000))  # fmt: skip
        for k, row in enumerate(rows)
    ])  # fmt: skip
    trajectory = message_trajectory(robot, message)
    assert np.allclose(trajectory.times, [0.5, 1.5])
    assert np.allclose(trajectory.q[0], np.arange(1, robot.nq + 1) * 0.1)
    assert np.allclose(trajectory.gripper, [0.5, 0.0])


def test_the_gif_and_mp4_have_a_frame_per_period_and_show_the_base_path(robot, tmp_path):
    world = load_world(config_dir() / "worlds" / "pick_and_place.yaml")
    start = robot.home.copy()
    start[:3] = world.robot_start
    goal = start.copy()
    goal[0] -= 0.6  # back, away from the table: a straight base move of 0.6 m in 6 s
    times = np.linspace(0.0, 6.0, 13)
    q = np.array([start + (goal - start) * t / 6.0 for t in times])
    trajectory = Trajectory(times, q, np.full(len(times), robot.config.gripper_open), np.zeros(len(times), int))
    path, mp4 = tmp_path / "move.gif", tmp_path / "move.mp4"
    result, frames = record_video(robot, world, trajectory, path, mp4, fps=5.0, speedup=2.0)
    assert result.contact_events == 0
    image = Image.open(path)
    assert image.size == (320, 240)
    # Pillow merges identical frames (the robot standing still) into one that lasts as long: the play time is kept
    durations = []
    for index in range(image.n_frames):
        image.seek(index)
        durations.append(image.info["duration"])
    assert image.n_frames <= frames and sum(durations) == frames * 200
    image.seek(0)
    # a frame every 0.4 s of simulated time over the run (start delay, 6 s of motion, settling)
    assert 6.0 / 0.4 <= frames <= (6.0 + 0.5 + 1.0) / 0.4 + 1
    red, green, blue = np.moveaxis(np.asarray(image.convert("RGB"), dtype=int), 2, 0)
    # gold under TinyRenderer's shading: red and green well above blue; nothing else in this world is (the floor
    # and furniture are grey, the boxes red, green or blue, the tray purple)
    gold = (red - blue > 60) & (green - blue > 40) & (red > 90)
    assert gold.sum() > 20, gold.sum()  # the dots of the path are in the picture
    assert PATH_COLOUR[0] - PATH_COLOUR[2] > 0.6  # the colour the check looks for
    # the MP4: the same frames at the same rate, the picture's size kept, the path in it too
    reader = imageio.get_reader(mp4, format="FFMPEG")
    meta = reader.get_meta_data()
    assert meta["fps"] == 5.0 and tuple(meta["size"]) == (320, 240) and meta["codec"] == "h264"
    assert reader.count_frames() == frames
    red, green, blue = np.moveaxis(reader.get_data(0).astype(int), 2, 0)
    assert ((red - blue > 60) & (green - blue > 40) & (red > 90)).sum() > 20
    reader.close()


def test_a_video_needs_a_file_and_an_even_size(robot):
    world = load_world(config_dir() / "worlds" / "pick_and_place.yaml")
    q = np.vstack([robot.home, robot.home])
    trajectory = Trajectory(np.array([0.0, 1.0]), q, np.full(2, robot.config.gripper_open), np.zeros(2, int))
    with pytest.raises(QueryError, match="give a GIF or an MP4"):
        record_video(robot, world, trajectory)
    with pytest.raises(QueryError, match="even"):
        record_video(robot, world, trajectory, gif="x.gif", size=(321, 240))
