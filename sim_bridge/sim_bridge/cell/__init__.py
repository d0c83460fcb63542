"""The simulated cell: PyBullet world and objects, the Panda and its tracker, the wrist camera."""
