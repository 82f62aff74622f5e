"""What the covariance tells a user: pose sweeps (sweep), speed and acceleration limits and the settled gate
(decisions), the excitation an IMU says (excitation_estimate)."""
