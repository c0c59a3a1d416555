"""Runtime: the executive that runs a task the way a plan says and records every execution.

Thesis Alg. 2.1 (the VAP run-time selector), Alg. 3.1 (VAP+ levels), Sec. 5.1 (re-planning when the
numbers move), Sec. 6.2 (soft errors and hard faults) and Sec. 4.1.18 (the hold state). See
``docs/runtime.md`` for a worked example.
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
    FixedPlan,
    Planner,
    Policy,
    Proposal,
    RecomputePlanner,
    VapPlus,
    VapThreshold,
    default_planner,
    modes_for_plan,
)
from vaplan.runtime.robot import NullRobot, RecordingRobot, Robot

__all__ = [
    "Executive", "ExecutionContext", "FailureHandling", "TrialResult", "Module", "choose_groups",
    "Success", "Retry", "Fault", "RETRY", "fault", "ABORTED",
    "Policy", "FixedPlan", "VapThreshold", "VapPlus", "Adaptive", "Proposal", "Planner",
    "RecomputePlanner", "default_planner", "modes_for_plan",
    "OperatorInterface", "TerminalOperator", "ScriptedOperator", "operator_module", "COMMANDS",
    "Robot", "NullRobot", "RecordingRobot",
    "Recorder", "MemoryRecorder", "SQLiteRecorder", "open_recorder", "trial_event", "EVENT_COLUMNS",
]
