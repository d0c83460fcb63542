# The objects of one scene, all in header.frame_id (the robot base frame).
std_msgs/Header header
Superquadric[] objects
