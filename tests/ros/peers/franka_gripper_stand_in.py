"""Test peer: a stand-in for franka_ros2's franka_gripper node, with its real interface.

franka_msgs' ~/move and ~/grasp actions and ~/joint_states (two finger positions = width / 2)
on node ``franka_gripper``, with the behaviour franka_gripper documents for the Franka Hand
(gripper_action_server.cpp, libfranka's Gripper): the opening changes at the goal's speed; an
object of width ``object_width`` (parameter, 0 = none) between the fingers stops a closing
motion there; a move that the object stops fails, a grasp succeeds when it stops within
``width - epsilon.inner .. width + epsilon.outer``; a cancel stops the fingers (CANCELED).
Every goal is accepted (franka_gripper accepts all). Used only where franka_msgs exists.
"""

import math
import time

import rclpy
from franka_msgs.action import Grasp, Move
from rclpy.action import ActionServer, CancelResponse
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

#: Control period of the simulated fingers [s].
STEP = 0.01


class FrankaGripperStandIn(Node):
    def __init__(self) -> None:
        super().__init__("franka_gripper")
        self._object = float(self.declare_parameter("object_width", 0.0).value)
        self._width = float(self.declare_parameter("start_width", 0.08).value)
        self._pub = self.create_publisher(JointState, "~/joint_states", 1)
        self.create_timer(1.0 / 15.0, self._publish)
        for name, action in (("~/move", Move), ("~/grasp", Grasp)):
            ActionServer(self, action, name, self._execute,
                         cancel_callback=lambda _: CancelResponse.ACCEPT)

    def _publish(self) -> None:
        msg = JointState(name=["fr3_finger_joint1", "fr3_finger_joint2"],
                         position=[self._width / 2.0, self._width / 2.0])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._pub.publish(msg)

    def _execute(self, handle):
        goal = handle.request
        grasp = hasattr(goal, "force")
        feedback = (Grasp if grasp else Move).Feedback()
        while True:
            if handle.is_cancel_requested:
                handle.canceled()
                return (Grasp if grasp else Move).Result(success=False, error="canceled")
            step = goal.speed * STEP
            target = goal.width
            lower = self._object if self._object > 0.0 and self._width >= self._object else 0.0
            if grasp:
                target = lower if goal.width < self._width else 0.08
            nxt = self._width + max(-step, min(step, target - self._width))
            blocked = nxt < lower
            self._width = max(nxt, lower)
            feedback.current_width = self._width
            handle.publish_feedback(feedback)
            if blocked or math.isclose(self._width, target, abs_tol=1e-9):
                break
            time.sleep(STEP)
        if grasp:
            ok = goal.width - goal.epsilon.inner < self._width < goal.width + goal.epsilon.outer
        else:
            ok = not blocked
        (handle.succeed if ok else handle.abort)()
        return (Grasp if grasp else Move).Result(success=ok,
                                                 error="" if ok else "fingers stopped")


def main() -> None:
    rclpy.init()
    node = FrankaGripperStandIn()
    executor = MultiThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
