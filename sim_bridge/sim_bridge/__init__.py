"""The simulated SQPD cell. This is the only package of the project that imports pybullet."""
