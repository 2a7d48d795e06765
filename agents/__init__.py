"""Planners (iLQR, MPPI) that plan on an env's torch twin and act in the env."""

from .base import Planner, PlanResult
from .evaluation import EvaluationResult, evaluate
from .ilqr import ILQR, ILQRResult, ILQRSettings
from .ilqr_settings import DEFAULT_STARTS, FAST_STARTS, ROBUST_STARTS
from .mppi import MPPI, MPPIResult, MPPISettings
from .zero import ZeroTorque

__all__ = [
    "DEFAULT_STARTS",
    "FAST_STARTS",
    "ROBUST_STARTS",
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
