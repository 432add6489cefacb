"""An animated GIF and an MP4 of a plan as the robot executes it: the plan run on the pybullet simulator core as the
executor streams it (sim_execute.py), rendered by TinyRenderer at a fixed rate of simulated time, with the planned
base path drawn on the floor as a line of gold dots (visual shapes only: they collide with nothing). The MP4 (H.264,
yuv420p, with imageio's ffmpeg) has the same frames at the same rate, without the GIF's 128-colour palette.

    python -m rlgp_bringup_scripts.demo --gif out/sorting.gif --mp4 out/sorting.mp4   # the demo writes both by default
"""

from __future__ import annotations

from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pybullet as p
from numpy.typing import ArrayLike
from PIL import Image

from rlgp_core.errors import QueryError
from rlgp_core.robot_model import RobotModel
from rlgp_core.world import World
from rlgp_planner.trajectory import Trajectory
from rlgp_ros_common.messages import stamp_seconds

from .sim_execute import SimExecution, execute_in_sim
from .sim_robot import Camera, SimRobot

PATH_COLOUR = (0.95, 0.75, 0.1, 1.0)
PATH_DOT_SPACING = 0.1  # m between the dots of the base path
PATH_DOT_RADIUS = 0.04  # m


def message_trajectory(robot: RobotModel, message) -> Trajectory:
    """The planner's Trajectory of a plan message's JointTrajectory (its points name the planning joints and the
    gripper, in any order)."""
    names = list(message.joint_names)
    rows = np.array([list(point.positions) for point in message.points], float)
    missing = [name for name in (*robot.joint_names, robot.config.gripper_joint) if name not in names]
    if missing:
        raise QueryError(f"the plan's trajectory has no joints {missing}; it names {names}")
    times = np.array([stamp_seconds(point.time_from_start) for point in message.points])
    q = rows[:, [names.index(name) for name in robot.joint_names]]
    gripper = rows[:, names.index(robot.config.gripper_joint)]
    return Trajectory(times, q, gripper, np.zeros(len(times), dtype=int))


def path_dots(base_xy: np.ndarray, spacing: float = PATH_DOT_SPACING) -> np.ndarray:
    """Points every `spacing` metres along the polyline base_xy (n x 2), its ends included."""
    segments = np.linalg.norm(np.diff(base_xy, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(segments)])
    if arc[-1] <= 0:
        return base_xy[:1]
    samples = np.linspace(0.0, arc[-1], max(2, int(arc[-1] / spacing) + 1))
    return np.column_stack([np.interp(samples, arc, base_xy[:, k]) for k in range(2)])


def _draw_path(sim: SimRobot, base_xy: np.ndarray) -> None:
    shape = p.createVisualShape(
        p.GEOM_CYLINDER, radius=PATH_DOT_RADIUS, length=0.004, rgbaColor=PATH_COLOUR, physicsClientId=sim.client
    )
    for x, y in path_dots(base_xy):
        p.createMultiBody(
            baseVisualShapeIndex=shape, basePosition=[float(x), float(y), 0.002], physicsClientId=sim.client
        )


def record_video(
    robot: RobotModel,
    world: World,
    trajectory,
    gif: str | Path | None = None,
    mp4: str | Path | None = None,
    fps: float = 5.0,
    speedup: float = 4.0,
    size: tuple[int, int] = (320, 240),
) -> tuple[SimExecution, int]:
    """Runs the trajectory and writes the GIF and the MP4 (either may be None, not both): a frame every
    speedup / fps seconds of simulated time, played at fps (so the robot moves `speedup` times faster than it did).
    Returns the run's result and the frame count. `size` must be even both ways for the MP4's yuv420p."""
    if gif is None and mp4 is None:
        raise QueryError("record_video: give a GIF or an MP4 path (or both)")
    if size[0] % 2 or size[1] % 2:
        raise QueryError(f"record_video: the frame size must be even both ways (yuv420p), got {size}")
    overview = Camera.overlooking(world)
    camera = Camera(overview.eye, overview.target, size[0], size[1], overview.fov_deg)
    period = speedup / fps
    frames: list[np.ndarray] = []
    drawn: list[bool] = []

    def on_sample(sim: SimRobot, t: float) -> None:
        if not drawn:
            _draw_path(sim, trajectory.q[:, :2])
            drawn.append(True)
        if t >= len(frames) * period:
            frames.append(sim.render(camera))

    result = execute_in_sim(robot, world, trajectory, on_sample=on_sample)
    if gif is not None:
        Path(gif).parent.mkdir(parents=True, exist_ok=True)
        images = [Image.fromarray(frame).convert("P", palette=Image.Palette.ADAPTIVE, colors=128) for frame in frames]
        images[0].save(gif, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0, optimize=True)
    if mp4 is not None:
        Path(mp4).parent.mkdir(parents=True, exist_ok=True)
        # macro_block_size 2: keep the picture's size (imageio would pad it to a multiple of 16)
        images_mp4: list[ArrayLike] = list(frames)  # imageio's stub asks for a list of ArrayLike (lists are invariant)
        imageio.mimwrite(
            mp4, images_mp4, format="FFMPEG", fps=fps, codec="libx264", pixelformat="yuv420p", macro_block_size=2
        )
    return result, len(frames)
