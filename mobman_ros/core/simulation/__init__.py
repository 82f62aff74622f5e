"""Monte Carlo simulation of the chain model, with a discretisation of its own (:mod:`.montecarlo`)."""

from .montecarlo import (DriveSchedule, cell_schedule_constant_accel, cell_schedule_constant_speed,
                         simulate_road_drive, simulate_white_base)

__all__ = ["DriveSchedule", "cell_schedule_constant_accel", "cell_schedule_constant_speed", "simulate_road_drive",
           "simulate_white_base"]
