# A solved task: its action sequence and one whole-body trajectory.
string task
# Grounded actions in order, e.g. "pick(obj1, table1)".
string[] actions
# All planning joints plus hand_motor_joint.
trajectory_msgs/JointTrajectory trajectory
PlanMetrics metrics
