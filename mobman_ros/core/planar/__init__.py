"""The planar stack that the Monte Carlo simulator and identification still take (builder, statespace,
covariance, transient, simulate); every other algorithm runs on the chain model. The tests also use it as an
independent formulation of the planar models."""
