"""Pure numerical core: one chain model of the robot, the algorithms over it. No ROS.

Typical use::

    from mobman_ros.core import load_any_model, spatial_stationary_covariance, SpatialTransientPropagator
    spec = load_any_model("ur5e_husky")                  # a path, or a bundled model's name; planar or URDF
    cov = spatial_stationary_covariance(spec, [0, -1.2, 1.6, -1.9, -1.57, 0], speed=0.8)
    cov.principal.variances                              # (3,) major, middle, minor, m^2
    cov.tip_pose_covariance                              # (6, 6) x y z rot x rot y rot z

Subpackages: ``model`` (model files into the chain model), ``dynamics`` (linearisation, state space, stationary
and transient covariance), ``analysis`` (sweeps, decisions, excitation estimates), ``identification``,
``planar`` (the planar stack the simulator and identification still take), ``kernels`` (compiled loops).
"""

from .dynamics.principal import PrincipalAxes, SpatialPrincipalAxes, principal_axes, principal_axes_3d
from .dynamics.spatial import (SpatialCovariance, SpatialLinearModel, build_spatial_model, chain_kinematics,
                               spatial_mean_deflection, spatial_stationary_covariance)
from .dynamics.spatial_transient import SpatialTransientPropagator
from .errors import (CoreError, ModelSpecError, NoStationaryCovarianceError, SingularMassMatrixError,
                     UnphysicalModelError)
from .model.robot import SpatialModelSpec, load_any_model, parse_any_model, planar_as_chain

__all__ = [
    "PrincipalAxes", "SpatialPrincipalAxes", "principal_axes", "principal_axes_3d",
    "SpatialCovariance", "SpatialLinearModel", "build_spatial_model", "chain_kinematics", "spatial_mean_deflection",
    "spatial_stationary_covariance", "SpatialTransientPropagator",
    "CoreError", "ModelSpecError", "NoStationaryCovarianceError", "SingularMassMatrixError", "UnphysicalModelError",
    "SpatialModelSpec", "load_any_model", "parse_any_model", "planar_as_chain",
]
