"""The co-design methods by name (``CodesignConfig.method``): one :class:`~train.codesign.step.Step` each."""

from __future__ import annotations

from .global_search import GlobalStep
from .paper import PaperStep
from .step import Step
from .trust_region import NewtonStep

STEPS: dict[str, type[Step]] = {step.name: step for step in (NewtonStep, GlobalStep, PaperStep)}
