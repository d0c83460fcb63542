"""Ask a running dynamics_server where the objects go under a few candidate pushes.

    source env.sh                           # or a sourced ROS 2 Jazzy + the built workspace
    dynamics_server &                       # or: ros2 run sqpd_ros dynamics_server
    python ros2_ws/src/sqpd_ros/examples/predict_push_client.py --pushes 8

The scene is a box and a cylinder standing on the table (superquadrics in the robot base frame;
exponents e1, e2 = 0.2, 0.2 for a box, 0.2, 1.0 for a cylinder). The request holds K candidate
pushes of the box, in the OBJECT_RELATIVE frame: one row (object index, yaw [rad], height above
the table [m], standoff from the object's centre [m]) per push, the yaws spread around the box;
the server predicts all K in one batched call and answers K x H x N poses (x y z qx qy qz qw).
The client prints where each object ends up after each push.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
import rclpy

from sqpd_core.cell import CellGeometry
from sqpd_core.data.objects import BOX_EXPONENTS, CYLINDER_EXPONENTS
from sqpd_interfaces.msg import Superquadric
from sqpd_interfaces.srv import PredictPush
from sqpd_ros.client import ServiceTimeoutError, call_service

#: (x, y, half-extents a1 a2 a3, exponents) of the scene's objects, upright on the table [m].
SCENE = ((0.40, 0.00, (0.03, 0.04, 0.025), BOX_EXPONENTS),
         (0.48, 0.09, (0.025, 0.025, 0.04), CYLINDER_EXPONENTS))


def scene(table_z: float) -> list[Superquadric]:
    """The objects of :data:`SCENE` resting on a table top at ``table_z`` [m]."""
    objects = []
    for i, (x, y, size, (e1, e2)) in enumerate(SCENE):
        obj = Superquadric(id=i, size=list(size), e1=e1, e2=e2)
        obj.pose.position.x, obj.pose.position.y = x, y
        obj.pose.position.z = table_z + size[2]  # the body frame sits at the centre
        obj.pose.orientation.w = 1.0
        objects.append(obj)
    return objects


def request(args: argparse.Namespace) -> PredictPush.Request:
    """K one-step OBJECT_RELATIVE pushes of object 0 at evenly spread yaws."""
    yaws = np.linspace(-math.pi, math.pi, args.pushes, endpoint=False)
    rows = np.array([[0.0, yaw, args.height, args.standoff] for yaw in yaws])
    return PredictPush.Request(objects=scene(args.table_z),
                               action_frame=PredictPush.Request.OBJECT_RELATIVE, horizon=1,
                               actions=rows.reshape(-1))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--service", default="/sqpd/predict_push", help="PredictPush service")
    parser.add_argument("--pushes", type=int, default=8, help="candidate pushes K, >= 1")
    parser.add_argument("--height", type=float, default=0.02,
                        help="push height above the table [m]")
    parser.add_argument("--standoff", type=float, default=0.08,
                        help="push start's distance from the box centre [m]")
    parser.add_argument("--table-z", type=float, default=CellGeometry.table_z,
                        help="table top height [m]; the server's table_z parameter must match")
    parser.add_argument("--timeout", type=float, default=60.0,
                        help="longest wait for the server and its answer [s]")
    args = parser.parse_args(argv)
    if args.pushes < 1:
        parser.error("--pushes must be >= 1")

    rclpy.init()
    node = rclpy.create_node("predict_push_client")
    try:
        client = node.create_client(PredictPush, args.service)
        if not client.wait_for_service(timeout_sec=args.timeout):
            print(f"{args.service} is not available: is dynamics_server running?",
                  file=sys.stderr)
            return 1
        try:  # resends a request whose answer Fast DDS dropped (see sqpd_ros.client)
            answer = call_service(client, request(args),
                                  lambda t: rclpy.spin_once(node, timeout_sec=t),
                                  timeout=args.timeout)
        except ServiceTimeoutError as err:
            print(err, file=sys.stderr)
            return 1
        if not answer.success:
            print(f"refused: {answer.message}", file=sys.stderr)
            return 1
        poses = np.asarray(answer.poses).reshape(answer.num_sequences, answer.horizon,
                                                 answer.num_objects, 7)
        print(f"{answer.num_sequences} pushes x {answer.num_objects} objects predicted in "
              f"{answer.compute_time_ms:.1f} ms")
        start = np.array([[x, y] for x, y, *_ in SCENE])
        yaws = np.asarray(request(args).actions).reshape(-1, 4)[:, 1]
        for k, yaw in enumerate(yaws):
            end = poses[k, -1, :, :2]  # (N, 2) x y after the last step [m]
            moved = 100.0 * np.linalg.norm(end - start, axis=1)  # [cm]
            print(f"push {k} yaw {math.degrees(yaw):+6.1f} deg -> " + "  ".join(
                f"object {i} at ({x:+.3f}, {y:+.3f}) m, moved {d:4.1f} cm"
                for i, ((x, y), d) in enumerate(zip(end, moved, strict=True))))
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
