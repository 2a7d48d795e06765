"""Planners (iLQR, MPPI) that plan on an env's torch twin and act in the env."""

from .base import Planner, PlanResult
from .mppi import MPPI, MPPIResult

__all__ = ["MPPI", "MPPIResult", "PlanResult", "Planner"]
