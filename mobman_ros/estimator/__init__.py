"""Online tip-variance estimator: plain inputs in, estimates out (no ROS).

The live node and the offline bag processor both feed this class, so their
results are the same for the same messages. Bad inputs are dropped and
counted with a reason, never raised.
"""

from .online import EstimatorConfig, Estimate, EstimatorError, Rejection, TipVarianceEstimator

__all__ = ["EstimatorConfig", "Estimate", "EstimatorError", "Rejection", "TipVarianceEstimator"]
