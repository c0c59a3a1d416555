"""Analysis and adaptivity: online re-planning, sensitivity, uncertainty, the thesis'
diagnostics (Ch. 3.4, Tables 5.5/5.6), probability predictors, Dask sweeps, HTML reports and
random tasks for tests and benchmarks (``synth``)."""

from vaplan.analysis.online import OnlinePlanner
from vaplan.analysis.sensitivity import (
    ParamInterval,
    SensitivityResult,
    Threshold,
    flip_plans,
    handover_threshold,
    sensitivity,
    tornado_plot,
)
from vaplan.analysis.uncertainty import UncertaintyResult, uncertainty

__all__ = [
    "OnlinePlanner", "UncertaintyResult", "uncertainty",
    "ParamInterval", "SensitivityResult", "Threshold", "sensitivity", "handover_threshold", "flip_plans",
    "tornado_plot",
]
