# A push the executor ran, published on /sqpd/executed_pushes when its motion ended (whether it
# succeeded or not; a goal refused before any motion is not published). What a recording needs to
# cut the cell's data into push tuples: the scene before `start`, the push, the scene after `header.stamp`.
std_msgs/Header header           # stamp: the motion ended (node clock); frame_id: the robot base frame
builtin_interfaces/Time start    # the motion started: its trajectory was sent (node clock)
Push push                        # the goal as executed (base frame)
float64 push_speed               # tool speed along the push line [m/s]
bool success                     # the arm reached the trajectory's end within tolerance
string message                   # why not, when success is false
