"""mobman_ros: tip vibration covariance of flexible mobile manipulators.

The numerical core (:mod:`mobman_ros.core`) knows nothing of ROS; nodes,
bag tools and commands only translate messages, parameters and files to it.
"""

__version__ = "0.1.0"
