"""The planar stack as an independent formulation of the planar models, for the tests only.

A planar arm's equations written as in the thesis (chapters 3 and 4): the mass matrix of a serial chain in the
x-z plane from its links' centroid Jacobians, its Lyapunov solve on the dense state space, its transient steps.
The package runs every model through the chain model (:func:`mobman_ros.core.model.robot.as_chain`); the tests
hold the chain's answers for planar models against these and against ``test/reference.py``'s closed forms and
frequency-domain integrals.
"""

import numpy as np

#: where a planar (x, z, angle) entry sits in the ROS order (x, y, z, rot x, rot y, rot z), and its sign: the planar
#: angle is about -y (MODEL.md section 2)
ROS_INDEX = (0, 2, 4)
ROS_SIGN = np.array([1.0, 1.0, -1.0])


def in_ros_order(planar) -> np.ndarray:
    """(6, 6) ROS-order covariance of a (3, 3) covariance of (x, z, planar angle); (6,) of a (3,) vector."""
    planar = np.asarray(planar, dtype=float)
    if planar.ndim == 1:
        out = np.zeros(6)
        out[list(ROS_INDEX)] = ROS_SIGN * planar
        return out
    out = np.zeros((6, 6))
    out[np.ix_(ROS_INDEX, ROS_INDEX)] = planar * np.outer(ROS_SIGN, ROS_SIGN)
    return out
