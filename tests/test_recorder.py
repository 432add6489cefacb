"""The MCAP recorder (rlgp_bringup_scripts/recorder.py) in its own process: what test publishers send over DDS is
read back with the mcap reader and decoded with mcap_ros2 from the schemas in the file alone."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from robot_helpers import node_env

from rlgp_bringup_scripts.recorder import SEPARATOR, message_definition

pytestmark = pytest.mark.integration

JOINTS, TRAJECTORIES = 50, 3
BURST = 500  # back to back: more than the recorder takes between two drains, if its queue were too short


def test_a_definition_holds_every_type_it_uses_once_after_a_separator():
    definition = message_definition("nav_msgs/msg/Odometry")
    blocks = definition.split(SEPARATOR + "\n")
    names = [block.splitlines()[0] for block in blocks[1:]]
    assert all(name.startswith("MSG: ") for name in names)
    used = {name[len("MSG: ") :] for name in names}
    assert len(used) == len(names)
    assert {"std_msgs/msg/Header", "builtin_interfaces/msg/Time", "geometry_msgs/msg/PoseWithCovariance",
            "geometry_msgs/msg/Pose", "geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion",
            "geometry_msgs/msg/TwistWithCovariance", "geometry_msgs/msg/Twist",
            "geometry_msgs/msg/Vector3"} == used  # fmt: skip
    assert "string child_frame_id" in blocks[0]


def test_what_goes_over_dds_is_recorded_decodable_counted_stamped_and_in_time_order(tmp_path):
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from visualization_msgs.msg import Marker, MarkerArray

    output = tmp_path / "run.mcap"
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    node = rclpy.create_node("recorder_test_publisher", context=context)
    latched_qos = QoSProfile(
        depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE
    )
    markers = node.create_publisher(MarkerArray, "/recorder_test/markers", latched_qos)
    joints = node.create_publisher(JointState, "/recorder_test/joint_states", 100)
    trajectories = node.create_publisher(JointTrajectory, "/recorder_test/trajectory", 10)
    burst = node.create_publisher(JointState, "/recorder_test/burst", BURST)  # holds them all until acknowledged
    # published before the recorder starts: only a transient-local subscription gets it
    markers.publish(MarkerArray(markers=[Marker(id=7, ns="plan")]))
    started = time.time_ns()
    recorder = subprocess.Popen(
        [sys.executable, "-m", "rlgp_bringup_scripts.recorder", "--output", str(output), "--topics",
         "/recorder_test/markers", "/recorder_test/joint_states", "/recorder_test/trajectory",
         "/recorder_test/burst"],
        env=node_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60.0
        while not all(publisher.get_subscription_count() for publisher in (joints, trajectories, markers, burst)):
            assert time.monotonic() < deadline and recorder.poll() is None, (
                recorder.poll() is not None and recorder.stdout.read()
            )
            time.sleep(0.05)
        sent_from = time.time_ns()
        for k in range(JOINTS):
            joints.publish(JointState(name=["arm_lift_joint"], position=[0.01 * k]))
            time.sleep(0.01)
        for k in range(TRAJECTORIES):
            trajectories.publish(JointTrajectory(joint_names=["arm_lift_joint"],
                                                 points=[JointTrajectoryPoint(positions=[float(k)])]))  # fmt: skip
        for k in range(BURST):
            burst.publish(JointState(name=["arm_lift_joint"], position=[float(k)]))
        sent_until = time.time_ns()
        time.sleep(1.0)  # reliable delivery of the last messages
    finally:
        recorder.send_signal(signal.SIGINT)
        out, _ = recorder.communicate(timeout=30)
        stopped = time.time_ns()
        node.destroy_node()
        rclpy.shutdown(context=context)
    assert recorder.returncode == 0, out

    with output.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        decoded = [(channel.topic, schema.name, channel.message_encoding, message, value)
                   for schema, channel, message, value in reader.iter_decoded_messages()]  # fmt: skip
    assert header.profile == "ros2"
    by_topic: dict[str, list] = {}
    for topic, schema, encoding, message, value in decoded:
        assert encoding == "cdr"
        by_topic.setdefault(topic, []).append((schema, message, value))
    assert {topic: len(items) for topic, items in by_topic.items()} == {
        "/recorder_test/markers": 1,
        "/recorder_test/joint_states": JOINTS,
        "/recorder_test/trajectory": TRAJECTORIES,
        "/recorder_test/burst": BURST,
    }
    assert summary.statistics.message_count == 1 + JOINTS + TRAJECTORIES + BURST
    assert by_topic["/recorder_test/markers"][0][0] == "visualization_msgs/msg/MarkerArray"
    assert by_topic["/recorder_test/markers"][0][2].markers[0].id == 7
    positions = [value.position[0] for _, _, value in by_topic["/recorder_test/joint_states"]]
    assert positions == pytest.approx([0.01 * k for k in range(JOINTS)])
    assert [value.points[0].positions[0] for _, _, value in by_topic["/recorder_test/trajectory"]] == [0.0, 1.0, 2.0]
    assert [value.position[0] for _, _, value in by_topic["/recorder_test/burst"]] == [float(k) for k in range(BURST)]
    for topic, items in by_topic.items():
        messages = [message for _, message, _ in items]
        assert [message.sequence for message in messages] == list(range(len(messages)))
        times = [message.log_time for message in messages]
        assert times == sorted(times)
        # publish time when the test sent it (the latched one before the recorder started), log time when received
        sent = (0, started) if topic == "/recorder_test/markers" else (sent_from, sent_until)
        assert all(sent[0] <= m.publish_time <= sent[1] and m.publish_time <= m.log_time <= stopped for m in messages)
