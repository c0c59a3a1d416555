"""The worlds of the thesis' Ch. 2 experiment (section 2.5.1): single-item, multi-item and
cluttered picking, as layouts of the picking cell (:mod:`vaplan.sim.picking.pick_world`).

The four items are the cell's four targets (distinct colours and shapes, the items the robot's
histogram recogniser and the operators know). Each trial is one random layout:

- ``single``: one of the four items, drawn uniformly, alone on the table (a position of the
  uncluttered grid, +-22 cm, any yaw);
- ``multi``: the four items on the uncluttered grid, separated, nothing else on the table;
- ``cluttered``: the four items and four other objects ("additional objects are used for the
  cluttered test, but not manipulated") dropped into a +-12 cm square and settled by physics,
  touching and occluding each other (the cell's cluttered layout with four clutter objects).

:func:`scenario_scene` builds a layout; :class:`ScenarioModules` is the cell's module provider on
these layouts (the modules, operators and outcome detector of the cell unchanged).
"""

from __future__ import annotations

import random
from dataclasses import replace

from vaplan.errors import InputError
from vaplan.sim.picking.pick_modules import CellModules
from vaplan.sim.picking.pick_state import TrialState
from vaplan.sim.picking.pick_world import Cell, CellScene, generate_cell_scene

__all__ = ["SCENARIOS", "SCENARIO_NAMES", "scenario_scene", "check_scenarios", "ScenarioModules"]

#: The Ch. 2 scenarios in the thesis' order (Tables 2.1-2.3's rows).
SCENARIOS = ("single", "multi", "cluttered")
#: Each scenario's row label in the thesis' tables.
SCENARIO_NAMES = {"single": "Single", "multi": "Multi", "cluttered": "Cluttered"}
#: Clutter objects in the cluttered scenario.
CLUTTER = 4


def scenario_scene(scenario: str, *, seed: int | None = None) -> CellScene:
    """A random layout of ``scenario`` (module docstring).

    Parameters
    ----------
    scenario : {"single", "multi", "cluttered"}
        The scenario.
    seed : int, optional
        The layout's seed (the same seed, the same layout).

    Returns
    -------
    CellScene

    Examples
    --------
    >>> [len(scenario_scene(s, seed=1).objects) for s in SCENARIOS]
    [1, 4, 8]
    >>> scenario_scene("single", seed=1).n_targets
    1
    """
    check_scenarios((scenario,))
    if scenario == "cluttered":
        return generate_cell_scene("cluttered", seed=seed, n_clutter=CLUTTER)
    sc = generate_cell_scene("uncluttered", seed=seed, n_clutter=0)
    if scenario == "multi":
        return sc
    k = random.Random(f"single-item-{seed}").randrange(len(sc.objects))
    return CellScene((replace(sc.objects[k], name="target0"),), "uncluttered", 1, seed)


def check_scenarios(scenarios) -> tuple[str, ...]:
    """``scenarios`` as a tuple in the thesis' order, or a one-line :class:`InputError`.

    Parameters
    ----------
    scenarios : iterable of str

    Returns
    -------
    tuple of str
    """
    got = tuple(scenarios)
    bad = [s for s in got if s not in SCENARIOS]
    if bad:
        raise InputError(f"unknown scenario {bad[0]!r}; expected one of {', '.join(SCENARIOS)}", place="--scenarios")
    if not got:
        raise InputError("no scenario given; expected one or more of " + ", ".join(SCENARIOS), place="--scenarios")
    return tuple(s for s in SCENARIOS if s in got)


class ScenarioModules(CellModules):
    """The picking cell's modules on the layouts of a Ch. 2 scenario.

    Parameters
    ----------
    scenario : {"single", "multi", "cluttered"}
        The scenario.
    seed : int
        Layouts and noise derive from ``(seed, trial_id)``.
    **options
        :class:`~vaplan.sim.picking.CellModules`' options.

    Notes
    -----
    The Ch. 2 trials end at their first fault (``max_failures=0``), so the cell's return to the
    imaging pose after a fault, which lays out the cell's own conditions, is never run; running it
    here is refused.
    """

    def __init__(self, scenario: str, *, seed: int = 0, **options) -> None:
        (self.scenario,) = check_scenarios((scenario,))
        super().__init__("cluttered" if scenario == "cluttered" else "uncluttered", seed=seed, **options)

    def new_trial(self, trial_id: str) -> TrialState:
        sc = scenario_scene(self.scenario, seed=self.layout_seed(trial_id))
        return TrialState(trial_id, Cell(sc, width=self.width, height=self.height))

    def _home(self, ctx):
        raise RuntimeError("a Ch. 2 trial ends at its first fault; it has no return home (run it with max_failures=0)")
