# One recognised (or ground-truth) object as a superquadric.
# Frame: the robot base frame (panda_link0 / fr3_link0) given by the enclosing header.

uint32 id                        # object id, stable within one scene; 0 is a valid id
geometry_msgs/Pose pose          # base frame; superquadric body frame (a1 along body x, a2 along y, a3 along z)
float64[3] size                  # a1 a2 a3: half-extents [m], each > 0
float64 e1                       # north-south (body z) shape exponent, in [0.2, 1.7]
float64 e2                       # east-west (body xy) shape exponent, in [0.2, 1.7]
float64 fit_error                # recognition residual [m] (mean radial distance), 0 if unknown
