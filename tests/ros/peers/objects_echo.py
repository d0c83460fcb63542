"""Test peer: echoes SuperquadricArray messages from /test/objects_in to /test/objects_out.

It marks what it relays (id + 1000, fit_error = number of objects) so the test can tell a relayed
message from its own. Runs as a separate OS process, so the exchange crosses real Fast DDS.
"""

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from sqpd_interfaces.msg import SuperquadricArray


class ObjectsEcho(Node):
    def __init__(self) -> None:
        super().__init__("objects_echo")
        self._pub = self.create_publisher(SuperquadricArray, "/test/objects_out", 10)
        self.create_subscription(SuperquadricArray, "/test/objects_in", self._on_objects, 10)

    def _on_objects(self, msg: SuperquadricArray) -> None:
        for obj in msg.objects:
            obj.id += 1000
            obj.fit_error = float(len(msg.objects))
        self._pub.publish(msg)


def main() -> None:
    rclpy.init()
    node = ObjectsEcho()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
