"""The real cell's gripper adapter: the cell's MoveGripper action on franka_gripper."""
