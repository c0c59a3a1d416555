"""The button cell's modules on :class:`vaplan.sim.CellProvider`: the robot reaches from a noisy
range reading, a simulated operator from their noisy judgement of the picture (1 px = 1 mm)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import vaplan
from button_cell import button_judge
from button_cell.button_world import CONTROL_DT, PARK_Z, ButtonWorld
from vaplan.sim import CellProvider, TrialBatch, TrialState

#: The robot's range sensor: the button's x with this much noise (metres).
SENSOR_NOISE = 0.012
#: Joystick speed at full deflection, m/s.
JOY = 0.1

SKELETON = """
format: vaplan/1
name: press a button
start: reach
subtasks: {P1: reach above the button, P2: press it}
nodes:
  reach:
    subtask: P1
    autonomous: {cost: 1, next: [{to: press, p: 0.5}], failure_to: reach}
    manual: {cost: 1, next: [{to: press, p: 0.5}], failure_to: reach}
  press:
    subtask: P2
    autonomous: {cost: 1, next: [{to: G, p: 0.5}], failure_to: reach}
    manual: {cost: 1, next: [{to: G, p: 0.5}], failure_to: reach}
  G: {goal: true}
"""


def skeleton():
    return vaplan.loads_task(SKELETON, source="button_skeleton.yaml")


@dataclass
class ButtonState(TrialState):
    goal_x: float | None = None  # where the finger is to go (the robot's or the operator's estimate)


def _servo_x(w: ButtonWorld, goal: float, speed: float, tol: float = 0.001) -> None:
    for _ in range(200):
        err = goal - w.finger[0]
        if abs(err) < tol:
            break
        w.command(max(-speed, min(speed, 4.0 * err)), 0.0)
        w.advance()
    w.hold()


def _press(w: ButtonWorld, speed: float) -> str:
    for _ in range(200):
        if w.deepest >= 0.006 or w.collisions:
            break
        w.command(0.0, -speed)
        w.advance()
    w.command(0.0, speed)
    while w.finger[1] < PARK_Z - 0.01:
        w.advance()
    w.hold()
    return "ok"


class ButtonModules(CellProvider):
    def new_trial(self, trial_id):
        rng = np.random.default_rng(self.layout_seed(trial_id))
        x = self.scenes(trial_id) if self.scenes is not None else float(rng.uniform(-0.15, 0.15))
        return ButtonState(trial_id, ButtonWorld(x))

    def autonomous_module(self, st, ctx, rng):
        w = st.cell
        if ctx.subtask == "P1":
            st.goal_x = w.button_x + float(rng.normal(0.0, SENSOR_NOISE))
            _servo_x(w, st.goal_x, 0.2)
            return "ok", 0.3  # the range reading's processing
        return _press(w, 0.1)

    def manual_module(self, st, ctx, rng, op):
        w = st.cell
        think = op.decision_time(rng, spread=0.3)
        if ctx.subtask == "P1":
            st.goal_x = w.button_x + float(rng.normal(0.0, op.px_noise / 1000))
            _servo_x(w, st.goal_x, JOY * op.aggressiveness)
            return "ok", think + op.latency
        return _press(w, JOY * 0.5), think

    def judge(self, st, subtask):
        return button_judge.after(st, subtask)

    def settle(self, st):
        st.cell.hold()
        st.cell.advance(int(round(0.2 / CONTROL_DT)))


@dataclass
class ButtonBatch(TrialBatch):
    def provider(self, task):
        from vaplan.sim import OperatorModel

        ops = {f"op{i + 1}": OperatorModel(f"op{i + 1}", px_noise=4.0 + 2 * i, think=1.5) for i in range(self.operators)}
        return ButtonModules(seed=self.seed, operators=ops)
