"""Planners (iLQR, MPPI) that plan on an env's torch twin and act in the env."""

from .base import Planner, PlanResult

__all__ = ["PlanResult", "Planner"]
