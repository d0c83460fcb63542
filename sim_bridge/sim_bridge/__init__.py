"""The simulated SQPD cell. The only package of the project that imports pybullet (via .quiet)."""
