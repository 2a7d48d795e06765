"""Planners (iLQR, MPPI) that plan on an env's torch twin and act in the env."""

from .base import Planner, PlanResult
from .evaluation import EvaluationResult, evaluate
from .ilqr import ILQR, ILQRResult, ILQRSettings
from .mppi import MPPI, MPPIResult, MPPISettings
from .zero import ZeroTorque

__all__ = [
    "EvaluationResult",
    "ZeroTorque",
    "evaluate",
    "ILQR",
    "ILQRResult",
    "ILQRSettings",
    "MPPI",
    "MPPIResult",
    "MPPISettings",
    "PlanResult",
    "Planner",
]
