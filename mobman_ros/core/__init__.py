"""Pure numerical core: models, excitations, covariance, simulation. No ROS.

Typical use::

    from mobman_ros.core import load_model, build_linear_model, stationary_covariance
    spec = load_model("config/quarter_car.yaml")
    model = build_linear_model(spec, [0.3, 0.5])
    cov = stationary_covariance(model, speed=5.0)
    cov.principal.variances  # (1, 2) [major, minor], m^2
"""

from .builder import LinearModel, build_linear_model, full_mass_matrix, modal_frequencies, normalize_theta
from .covariance import (CovarianceResult, mean_tip_deflection, static_mean_deflection,
                         stationary_covariance)
from .errors import (CoreError, ModelSpecError, NoStationaryCovarianceError, SingularMassMatrixError,
                     UnphysicalModelError)
from .principal import PrincipalAxes, ellipse_points, principal_axes
from .spec import ModelSpec, load_model, model_to_dict, parse_model
from .statespace import StateSpace, build_state_space
from .transient import TransientPropagator

__all__ = [
    "LinearModel", "build_linear_model", "full_mass_matrix", "modal_frequencies", "normalize_theta",
    "CovarianceResult", "stationary_covariance", "static_mean_deflection", "mean_tip_deflection",
    "CoreError", "ModelSpecError", "NoStationaryCovarianceError", "SingularMassMatrixError",
    "UnphysicalModelError", "PrincipalAxes", "principal_axes", "ellipse_points",
    "ModelSpec", "load_model", "model_to_dict", "parse_model", "StateSpace", "build_state_space",
    "TransientPropagator",
]
