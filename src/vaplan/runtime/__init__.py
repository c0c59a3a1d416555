"""Runtime: the executive that runs a task the way a plan says and records every execution.

Thesis Alg. 2.1 (the VAP run-time selector), Alg. 3.1 (VAP+ levels), Sec. 5.1 (re-planning when the
numbers move), Sec. 6.2 (soft errors and hard faults) and Sec. 4.1.18 (the hold state). See
``docs/runtime.md`` for a worked example.

- :mod:`~vaplan.runtime.executive` - the executive's tick loop, failure handling and caps;
- :mod:`~vaplan.runtime.policies` - which module runs at each node (fixed plan, VAP, VAP+, adaptive);
- :mod:`~vaplan.runtime.operator` - the operator interface, at a terminal or scripted (the console
  adds a browser one);
- :mod:`~vaplan.runtime.robot` - the narrow robot interface (hold / resume);
- :mod:`~vaplan.runtime.outcomes` - what a module returns (success, retry, fault);
- :mod:`~vaplan.runtime.journal` - the recorders (memory, crash-safe SQLite journal, forwarding to
  the trial store);
- :mod:`~vaplan.runtime.bt` - the py_trees form of a plan (``vaplan[bt]``).

Which outcome group a mode follows is the engine's rule (:func:`vaplan.engine.chosen_groups`).
"""

from vaplan.runtime.executive import (
    ExecutionContext,
    Executive,
    FailureHandling,
    Module,
    TrialResult,
    choose_groups,
)
from vaplan.runtime.journal import (
    EVENT_COLUMNS,
    MemoryRecorder,
    Recorder,
    SQLiteRecorder,
    open_recorder,
    trial_event,
)
from vaplan.runtime.operator import (
    COMMANDS,
    OperatorInterface,
    ScriptedOperator,
    TerminalOperator,
    operator_module,
)
from vaplan.runtime.outcomes import ABORTED, RETRY, Fault, Retry, Success, fault
from vaplan.runtime.policies import (
    Adaptive,
    ContextAware,
    FixedPlan,
    OperatorLevel,
    Planner,
    Policy,
    Proposal,
    RecomputePlanner,
    VapPlus,
    VapThreshold,
    default_planner,
    modes_for_plan,
)
from vaplan.runtime.robot import NullRobot, RecordingRobot, Robot, SimRobot

__all__ = [
    "Executive", "ExecutionContext", "FailureHandling", "TrialResult", "Module", "choose_groups",
    "Success", "Retry", "Fault", "RETRY", "fault", "ABORTED",
    "Policy", "FixedPlan", "ContextAware", "VapThreshold", "VapPlus", "OperatorLevel", "Adaptive", "Proposal", "Planner",
    "RecomputePlanner", "default_planner", "modes_for_plan",
    "OperatorInterface", "TerminalOperator", "ScriptedOperator", "operator_module", "COMMANDS",
    "Robot", "NullRobot", "RecordingRobot", "SimRobot",
    "Recorder", "MemoryRecorder", "SQLiteRecorder", "open_recorder", "trial_event", "EVENT_COLUMNS",
]
