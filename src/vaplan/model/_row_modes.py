"""The modes of a trial-log row (thesis sections 5.2 and 6.2: what is logged).

A row of a trial log is one module execution in a node's mode (:data:`~vaplan.model.AUTONOMOUS`,
:data:`~vaplan.model.MANUAL`, :data:`~vaplan.model.FIXED`), or one of two rows that are no module's
execution: a :data:`RECOVERY` row (the time spent recovering from the fault just before it) and a
:data:`HOLD` row (time the robot was held). The runtime writes these rows and the trial store reads
them, so the names live here, below both.
"""

from __future__ import annotations

from vaplan.model._task import AUTONOMOUS, FIXED, MANUAL

__all__ = ["RECOVERY", "HOLD", "ROW_MODES", "NOT_EXECUTIONS"]

#: A recovery row: the time spent recovering from the fault of the execution just before it.
RECOVERY = "recovery"
#: A hold row: the robot held still (operator hold, a dropped console) at ``node`` from ``start`` to
#: ``end``. Not module time: fitting and measured costs leave hold rows out.
HOLD = "hold"
#: Every mode a trial-log row may have, in the order the store's codes number them.
ROW_MODES: tuple[str, ...] = (AUTONOMOUS, MANUAL, FIXED, RECOVERY, HOLD)
#: Modes whose rows are not executions of a module (no ``next_node``; never counted as one).
NOT_EXECUTIONS: tuple[str, ...] = (RECOVERY, HOLD)
