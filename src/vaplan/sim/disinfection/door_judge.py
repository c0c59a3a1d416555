"""The disinfection cell's judge: outcome detection from the simulator's ground truth (never used to
act), after each module (section 5.2).

A module failed when it left the robot in contact with the door, the wall or the handle, or did
not achieve what its subtask is for: the handle in view (P1-P3), the estimate on the handle (P1),
the base parallel to the door and at the stand-off (P2), the handle on the arm's line at the
working distance (P3), the bounds' centre on the grip (P4), the coverage model right for the handle
(P5), the nozzle at the coverage start (P6), the coverage at least
:data:`~vaplan.sim.disinfection.coverage.COVERAGE_THRESHOLD` (P7).
"""

from __future__ import annotations

import math

import numpy as np

from vaplan.sim.disinfection.coverage import COVERAGE_THRESHOLD, coverage_path
from vaplan.sim.disinfection.door_state import TrialState
from vaplan.sim.disinfection.door_world import DOOR_X, SPRAY_STANDOFF, STANDOFF

__all__ = ["Judge", "JUDGE"]

class Judge:
    """Outcome detection from the simulator's ground truth (never used to act)."""

    MAX_YAW = math.radians(3.5)
    MAX_DISTANCE = 0.06
    MAX_LATERAL = 0.05
    MAX_CENTRE = 0.03
    MAX_START = 0.035

    @staticmethod
    def collision(st: TrialState) -> str | None:
        return f"collision with the {st.cell.collisions[0].replace('handle_', 'handle ')}" if st.cell.collisions else None

    @staticmethod
    def in_view(st: TrialState) -> bool:
        c = st.cell
        col, row, z = c.project(c.handle_center(), true=True)
        return z > 0 and 4 <= col <= c.width - 5 and 4 <= row <= c.height - 5

    def after(self, st: TrialState, sub: str) -> str | None:
        """The fault of subtask ``sub`` just run, or None (success)."""
        c = st.cell
        hit = self.collision(st)
        if hit:
            return hit
        truth = c.handle_center()
        if sub in ("P1", "P2", "P3") and not self.in_view(st):
            return "tracking lost: handle out of view"
        if sub == "P1":
            # the estimate where the robot believes it is against the handle where the robot is
            if st.target is None or np.linalg.norm(c.to_base(st.target) - c.to_base(truth, true=True)) > 0.08:
                return "wrong target"
        elif sub == "P2":
            x, y, yaw = c.base_pose_true
            if abs(yaw) > self.MAX_YAW:
                return f"misaligned: base {math.degrees(yaw):+.1f} deg to the door"
            if abs((DOOR_X - x) - STANDOFF) > 0.10:
                return "misaligned: not at the stand-off"
        elif sub == "P3":
            b = c.to_base(truth, true=True)
            if abs(b[1]) > self.MAX_LATERAL:
                return f"tracking: handle {100 * b[1]:+.0f} cm off the arm's line"
            if abs((DOOR_X - c.base_pose_true[0]) - STANDOFF) > self.MAX_DISTANCE:
                return "tracking: not at the working distance"
        elif sub == "P4":
            # in the base frame: the odometry's drift is the robot's, not the bounds' error
            if st.centre is None or np.linalg.norm(c.to_base(st.centre)[1:] - c.to_base(truth, true=True)[1:]) \
                    > self.MAX_CENTRE:
                return "kinematic bounds off the handle"
        elif sub == "P5":
            if st.model != c.scene.handle:
                return f"coverage model {st.model} for a {c.scene.handle}"
        elif sub == "P6":
            start = self.start_point(st)
            if start is None or np.linalg.norm(c.to_base(c.nozzle_true, true=True) - c.to_base(start)) > self.MAX_START:
                return "nozzle not at the coverage start"
        elif sub == "P7":
            cov = st.cell.dose.coverage()
            if cov < COVERAGE_THRESHOLD:
                return f"coverage {100 * cov:.1f}% below {100 * COVERAGE_THRESHOLD:.0f}%"
        return None

    @staticmethod
    def start_point(st: TrialState) -> np.ndarray | None:
        if st.centre is None or st.half is None:
            return None
        pos, _ = coverage_path(st.centre, st.half, st.model or "knob", standoff=SPRAY_STANDOFF)
        return pos[0]

JUDGE = Judge()
