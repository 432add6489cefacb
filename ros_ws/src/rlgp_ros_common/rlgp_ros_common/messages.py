"""Conversions between ROS messages and the plain numpy values the algorithm modules take, shared by the nodes."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker


def point_to_array(point: Point) -> np.ndarray:
    return np.array([point.x, point.y, point.z], float)


def array_to_point(x: np.ndarray) -> Point:
    return Point(x=float(x[0]), y=float(x[1]), z=float(x[2]))


def seconds_to_duration(seconds: float) -> Duration:
    # rounding to whole nanoseconds first carries into the second (0.9999999999 s is 1 s, not 0 s)
    whole, nanosec = divmod(round(seconds * 1e9), 1_000_000_000)
    return Duration(sec=whole, nanosec=nanosec)


def stamp_seconds(stamp) -> float:
    """A builtin_interfaces Time or Duration message in seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def marker(
    namespace: str,
    identifier: int,
    kind: int,
    scale: float,
    rgba: tuple[float, float, float, float],
    frame_id: str,
    stamp,
) -> Marker:
    """An RViz marker to ADD with identity orientation and the same scale on all three axes; the caller fills in
    its points."""
    m = Marker(ns=namespace, id=identifier, type=kind, action=Marker.ADD)
    m.header.frame_id, m.header.stamp = frame_id, stamp
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = scale
    m.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
    return m
