# Ground truth of the pybullet stand-in HSR (tests only; a real robot has no such topic).
builtin_interfaces/Time stamp
# Movable objects of the world and their poses in the odom (world) frame.
string[] object_names
geometry_msgs/Pose[] object_poses
# The object (or drawer knob) attached to the hand; empty when none.
string held_object
# World bodies (furniture, drawers, objects) the robot touches now; the floor and the held object excluded.
string[] robot_contacts
# Robot-vs-furniture contact episodes since the start (a new touch of a table, tray, cabinet, drawer or wall).
uint32 contact_events
# Drawers of the world and how far each is pulled out (m).
string[] drawer_names
float64[] drawer_openings
