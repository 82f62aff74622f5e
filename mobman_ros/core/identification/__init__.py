"""Identification of dynamic parameter deviations from harmonic tip amplitudes (identify, harmonic)."""
