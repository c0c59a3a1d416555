"""The assisted P6 of the disinfection cell (mode ``assisted``, degree 0.5): the person marks the
coverage start on the image, the robot servos there.

The HUD shows the picture with the kinematic bounds' box and the planned start of the coverage
loop (:func:`~vaplan.sim.disinfection.coverage.coverage_path`'s first point, beside the grip's
end). The person marks where the loop should start: judged against the handle they see, at the
offset from it that the plan has from its bounds (:func:`operator_mark`: the simulated operator's
handle centre, :func:`~vaplan.sim.disinfection.door_operators.seen_handle` with their noise, plus
the planned start's offset from the bounds' centre on the picture); a live person clicks it
(:meth:`~vaplan.sim.disinfection.door_teleop.TeleopDoor.perform` with ``"P6/assisted"``). The
system moves the plan to start there: the loop moves rigidly with the handle, so the bounds shift
sideways and up or down (their depth stays) to where the mark less the planned start's offset puts
the handle's centre on the ray through it (the person corrects where the bounds put the handle; a
mark more than 15 cm off is refused). The robot servos the nozzle to the moved plan's start
(:func:`~vaplan.sim.disinfection.door_motion.servo_nozzle`, as the autonomous P6), aimed at the
bounds' centre; P7 then runs the moved loop. The judge checks what it checks of every P6: the
nozzle at the plan's start.

Time: the person's decision time, one glance and a click (1 s, their latency), then the servo's
motion and the robot's processing of the click (:data:`~vaplan.sim.disinfection.door_autonomous.PROCESS_S`).
"""

from __future__ import annotations

import numpy as np

from vaplan.runtime import Fault
from vaplan.sim.disinfection.door_autonomous import PROCESS_S
from vaplan.sim.disinfection.door_judge import JUDGE, Judge
from vaplan.sim.disinfection.door_motion import cam_to_world, ready_arm, servo_nozzle
from vaplan.sim.disinfection.door_operators import seen_handle, think
from vaplan.sim.disinfection.door_state import TrialState
from vaplan.sim.operator_model import OperatorModel
from vaplan.sim.seeds import seed_of

__all__ = ["ASSISTED", "operator_mark", "move_to_mark", "servo_to_mark", "run_assisted", "LIVE_SUBTASK"]

#: The mode name of the assisted P6 in the cell's task (``skeleton(modes=True)``).
ASSISTED = "assisted"
#: The subtask name the live session is handed for an assisted P6 (its own controls: a click).
LIVE_SUBTASK = "P6/assisted"


def operator_mark(st: TrialState, rng, op: OperatorModel) -> tuple[tuple[float, float] | None, float]:
    """The simulated operator's mark of the coverage start: the middle of the handle's box as they
    see it (:func:`~vaplan.sim.disinfection.door_operators.seen_handle`) plus the planned start's offset
    from the bounds' centre on the picture (the HUD's overlay); ``None`` when they see no handle or
    there is no plan. Returns ``(mark, seconds)``."""
    extra = think(st, op, rng) + op.latency + 1.0  # a look and a click
    start = Judge.start_point(st)
    if start is None:
        return None, extra
    c = st.cell
    s_col, s_row, s_z = c.project(start)
    c_col, c_row, c_z = c.project(st.centre)
    if s_z <= 0 or c_z <= 0:
        return None, extra
    # they look for the handle at the bounds' box the HUD draws (not at the arm in the picture)
    _f, _centre, box = seen_handle(st, op, rng, near=(c_col, c_row))
    if box is None:
        return None, extra
    centre = ((box[0] + box[2]) / 2, (box[1] + box[3]) / 2)  # the middle of the handle they see
    return (float(centre[0] + s_col - c_col), float(centre[1] + s_row - c_row)), extra


def move_to_mark(st: TrialState, mark: tuple[float, float]) -> str:
    """Move the plan so that it starts at the marked image point: the loop moves rigidly with the
    handle, so the mark less the planned start's offset from the bounds' centre on the picture is
    where the handle's centre is; the bounds shift sideways and up or down to the point on the ray
    through it at their depth. ``"ok"`` or why not."""
    start = Judge.start_point(st)
    if start is None:
        return "no coverage plan"
    c = st.cell
    s_col, s_row, s_z = c.project(start)
    c_col, c_row, z = c.project(st.centre)
    if not (s_z > 0 and z > 0):
        return "coverage start out of view"
    col, row = mark[0] - (s_col - c_col), mark[1] - (s_row - c_row)
    cx, cy = (c.width - 1) / 2, (c.height - 1) / 2
    p = cam_to_world(c, [(col - cx) / c.focal * z, (cy - row) / c.focal * z, z])
    shift = np.asarray(p, float) - np.asarray(st.centre, float)
    shift[0] = 0.0  # the image gives the side and the height; the bounds keep their depth
    if float(np.linalg.norm(shift)) > 0.15:  # a mark far off the plan is something else than the handle
        return "coverage start marked off the handle"
    st.centre = np.asarray(st.centre, float) + shift
    return "ok"


def servo_to_mark(st: TrialState, mark: tuple[float, float] | None, extra: float) -> tuple[str, float]:
    """The robot's half: the bounds moved to the mark and the nozzle servoed to the coverage start.

    Parameters
    ----------
    st : TrialState
        The trial.
    mark : tuple of (float, float) or None
        The image point marked (None: the person marked nothing).
    extra : float
        The person's seconds so far.

    Returns
    -------
    tuple of (str, float)
        The verdict and the seconds the world's clock did not see.
    """
    if Judge.start_point(st) is None:
        return "no coverage plan", extra
    if mark is None:
        return "no coverage start marked", extra
    verdict = move_to_mark(st, mark)
    if verdict != "ok":
        return verdict, extra + PROCESS_S
    start = Judge.start_point(st)
    ok = servo_nozzle(st, start, st.centre, timeout=20.0)
    if st.cell.collisions:
        return JUDGE.collision(st) or "collision", extra + PROCESS_S
    return ("ok" if ok else "placement timeout"), extra + PROCESS_S


def run_assisted(mods, ctx, mode: str = ASSISTED):
    """Run the assisted P6 of ``ctx`` on ``mods``' trial (a
    :class:`~vaplan.sim.disinfection.door_modules.DoorModules`) and judge it: the person's mark
    (the simulated operator, or the live session's person, waited for without the session's
    lock), then the robot's servo.

    Parameters
    ----------
    mods : DoorModules
        The provider.
    ctx : vaplan.runtime.ExecutionContext
        The execution.
    mode : str, default :data:`ASSISTED`

    Returns
    -------
    Success, Retry or Fault
    """
    with mods.locked():
        done = mods.dispatch(ctx, mode)
        if done is not None:
            return done
        if ctx.subtask != "P6":
            return Fault(f"no assisted module for {ctx.subtask}", 0.0)
        st = mods.trial(ctx)
        ready_arm(st)  # a stowed arm is unfolded first, as before every module
        rng = np.random.default_rng(seed_of(mods.seed, *mods.noise_parts(ctx, mode)))
        t0 = st.cell.time
        st.cell.collisions.clear()
        if mods.live is None:
            mark, extra = operator_mark(st, rng, mods.operator(ctx))
    if mods.live is not None:
        verdict, extra = mods.live.perform(st, LIVE_SUBTASK, timeout=mods.live_timeout)
        mark = getattr(mods.live, "mark", None) if verdict == "ok" else None
        if verdict != "ok":
            with mods.locked():
                return mods._outcome(ctx, st, (verdict, extra), t0)
    with mods.locked():
        if mods.live is not None:
            mods.live.attach(st, subtask="P6", autonomous=True)  # the robot's turn
        return mods._outcome(ctx, st, servo_to_mark(st, mark, extra), t0)
