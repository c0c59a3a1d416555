"""The simulated cells a person can run live: :data:`CELLS`, read by ``vaplan serve --cell``, the
console (:mod:`vaplan.web.cellview`) and the teleop router (:mod:`vaplan.web.routers.teleop`).

An entry names the cell's package, the bundled task it runs (``vaplan/examples/<example>.yaml``)
and the options its package's two factories take: ``teleop_session(seed=, **options)``, the live
session a person works in, and ``live_modules(session, seed=, live_timeout=, **options)``, the
cell's module provider with its manual modules done in that session. Importing this module
imports no cell (the CLI's parser reads the names).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any

from vaplan._checks import check_choice

__all__ = ["CellEntry", "CELLS", "register_cell", "cell_entry"]


@dataclass(frozen=True)
class CellEntry:
    """One ``--cell`` value.

    Attributes
    ----------
    name : str
        The value.
    package : str
        The cell's package (it defines ``teleop_session`` and ``live_modules``).
    example : str
        The bundled task file's name without ``.yaml``.
    options : dict
        What the package's factories get besides the seed (e.g. the picking cell's condition).
    """

    name: str
    package: str
    example: str
    options: dict = field(default_factory=dict)

    def _package(self):
        return importlib.import_module(self.package)

    def task(self):
        """The bundled task the cell runs live.

        Returns
        -------
        Task
        """
        from importlib import resources

        from vaplan.model import load_task

        return load_task(str(resources.files("vaplan") / "examples" / f"{self.example}.yaml"))

    def session(self, *, seed: int = 0, **options: Any):
        """A new live teleop session of the cell (``options``: the package's test options).

        Parameters
        ----------
        seed : int, default 0
            Layout seed of the stand-alone cell shown before a trial.
        **options
            More options of the package's ``teleop_session``.

        Returns
        -------
        LiveSession
        """
        return self._package().teleop_session(seed=seed, **self.options, **options)

    def live_modules(self, session, *, seed: int = 0, live_timeout: float | None = 600.0):
        """The cell's module provider with its manual modules done in ``session``.

        Parameters
        ----------
        session : LiveSession
            From :meth:`session`.
        seed : int, default 0
            Layout seed.
        live_timeout : float or None, default 600.0
            Seconds a manual subtask waits for the person.

        Returns
        -------
        CellProvider
        """
        return self._package().live_modules(session, seed=seed, live_timeout=live_timeout, **self.options)


#: Every ``--cell`` value: the picking cell's two conditions and the disinfection cell.
CELLS: dict[str, CellEntry] = {}


def register_cell(entry: CellEntry) -> None:
    """Add (or replace) a ``--cell`` value.

    Parameters
    ----------
    entry : CellEntry
        The cell.
    """
    CELLS[entry.name] = entry


def cell_entry(name: str) -> CellEntry:
    """The entry of ``name``; a one-line error naming the choices otherwise.

    Parameters
    ----------
    name : str
        A ``--cell`` value.

    Returns
    -------
    CellEntry

    Raises
    ------
    vaplan.errors.InputError
        For an unknown name.
    """
    got = CELLS.get(name)
    if got is None:
        check_choice(name, "", CELLS, place="--cell")
    return got


for _condition in ("uncluttered", "cluttered"):
    register_cell(CellEntry(_condition, "vaplan.sim.picking", f"bin_picking_{_condition}", {"condition": _condition}))
register_cell(CellEntry("disinfection", "vaplan.sim.disinfection", "disinfection"))
