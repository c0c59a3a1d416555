"""The button cell's world: a two-axis finger over a spring-loaded button, in MuJoCo."""

from __future__ import annotations

import numpy as np

from vaplan.errors import require

#: Physics step and control period, seconds.
TIMESTEP, CONTROL_DT = 0.01, 0.05
#: The button cap's radius and its travel that counts as a click, metres.
CAP_RADIUS, CLICK = 0.012, 0.004
#: The finger's height above the table when parked, metres.
PARK_Z = 0.10

XML = """<mujoco model="button_cell">
  <option timestep="{dt}" integrator="implicitfast"/>
  <worldbody>
    <geom name="table" type="plane" size="0.5 0.5 0.01"/>
    <body name="button" pos="{bx:.4f} 0 0.02">
      <joint name="travel" type="slide" axis="0 0 1" range="-0.008 0" stiffness="200" damping="2"/>
      <geom name="cap" type="cylinder" size="{r} 0.005" mass="0.02"/>
    </body>
    <body name="finger" pos="0 0 0">
      <joint name="fx" type="slide" axis="1 0 0" range="-0.3 0.3" damping="10"/>
      <joint name="fz" type="slide" axis="0 0 1" range="0.0 0.2" damping="10"/>
      <geom name="tip" type="sphere" size="0.004" mass="0.1"/>
    </body>
  </worldbody>
  <actuator>
    <position name="ax" joint="fx" kp="2000" kv="100"/>
    <position name="az" joint="fz" kp="2000" kv="100"/>
  </actuator>
</mujoco>"""


class ButtonWorld:
    """One trial's world: the button at ``button_x`` (metres), the finger parked at the origin."""

    def __init__(self, button_x: float) -> None:
        mj = self.mujoco = require("mujoco", "sim")
        self.model = mj.MjModel.from_xml_string(XML.format(dt=TIMESTEP, bx=button_x, r=CAP_RADIUS))
        self.data = mj.MjData(self.model)
        self.button_x = button_x
        self._qx, self._qz = (int(self.model.jnt_qposadr[self.model.joint(n).id]) for n in ("fx", "fz"))
        self._travel = int(self.model.jnt_qposadr[self.model.joint("travel").id])
        self._tip, self._table = self.model.geom("tip").id, self.model.geom("table").id
        self.data.qpos[self._qz] = PARK_Z
        self.set = np.array([0.0, PARK_Z])
        self.velocity = np.zeros(2)
        mj.mj_forward(self.model, self.data)
        self.collisions: list[str] = []
        self.deepest = 0.0  # the button's largest travel so far (the judge's)
        self.frames_rendered = 0

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def finger(self) -> np.ndarray:
        """The finger's ``(x, z)`` (its joint readings: the robot's own odometry)."""
        return np.array([self.data.qpos[self._qx], self.data.qpos[self._qz]])

    def command(self, vx: float, vz: float) -> None:
        self.velocity = np.array([vx, vz], float)

    def hold(self) -> None:
        self.velocity = np.zeros(2)
        self.set = self.finger.copy()

    def advance(self, periods: int = 1) -> None:
        mj = self.mujoco
        for _ in range(periods):
            self.set = np.clip(self.set + self.velocity * CONTROL_DT, [-0.3, 0.0], [0.3, 0.2])
            self.data.ctrl[:] = self.set
            mj.mj_step(self.model, self.data, nstep=int(round(CONTROL_DT / TIMESTEP)))
            self.deepest = max(self.deepest, -float(self.data.qpos[self._travel]))
            for k in range(self.data.ncon):
                c = self.data.contact[k]
                if {int(c.geom1), int(c.geom2)} == {self._tip, self._table}:
                    self.collisions.append("table")

    def close(self) -> None:
        """Nothing to free."""
