"""The algorithms over the chain model: its linearisation, state space and stationary covariance (spatial), the
step propagator (spatial_transient), a state matrix's modes or dense forms (modes), the road's delay lines (delay),
excitations (excitation), linear algebra (linalg) and principal axes (principal)."""
