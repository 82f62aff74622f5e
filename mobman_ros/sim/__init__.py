"""Synthetic recordings with ground truth, made with the core's simulator."""
