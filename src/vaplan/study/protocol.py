"""The study protocol: ``DIR/study.yaml`` in the ``vaplan-study/1`` format, its validation and
:func:`make_protocol` (what ``vaplan study init`` writes).

The file::

    format: vaplan-study/1
    task: task.yaml            # the task graph, relative to DIR
    cell: uncluttered          # uncluttered | cluttered | disinfection | sampled | ros1
    condition: uncluttered     # recorded with every trial; or several:
    # conditions: [uncluttered, cluttered]   # each operator runs every phase under each, in turn
    # condition_order: latin   # latin | random: the order of the conditions per operator
    seed: 0
    consent: true              # an operator signs in only with the consent box ticked
    fit: pooled                # pooled | per_operator | both
    operators: [op1, op2]      # pseudonymous ids, no names
    plans:                     # name: the subtasks run autonomously
      auto: [P1, P2, P3]
      manual: []
    phases:                    # in this order; data is required, validation needs data before it
      - name: training         # free trials, never fitted
        plans: [manual]
        trials: 1              # per operator, the plans taken in turn
        order: latin           # latin (a balanced Latin square) | random (seeded)
      - name: data             # fitted: every round runs every plan once
        plans: [auto, manual]
        rounds: 3
        order: latin
        break_after: true
      - name: validation       # every level's plan of the fitted task, trials each
        levels: [0, 1, 2, 3]   # or "all"
        trials: 3
        order: random
        questionnaires: [nasa-tlx, likert]   # after each level's block
    likert:                    # the protocol's own items (1..scale)
      - {id: trust, text: "I trusted the robot.", scale: 7}

Every error is one line naming the file and the key path, e.g. ``study.yaml: phases[1].plans[2]:
unknown plan 'fast' (the plans are auto, manual)``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from vaplan.errors import InputError

__all__ = ["FORMAT", "CELLS", "FIT_RULES", "ORDERS", "PHASES", "QUESTIONNAIRES", "Phase", "LikertItem",
           "Protocol", "load_protocol", "parse_protocol", "dump_protocol", "write_protocol", "make_protocol",
           "data_plans", "plan_name", "PROTOCOL_FILE"]

FORMAT = "vaplan-study/1"
PROTOCOL_FILE = "study.yaml"
#: ``cell`` values: the simulated cells of :data:`vaplan.sim.CELLS`, ``sampled`` (modules drawn
#: from the task file's own numbers, no physics) and ``ros1`` (a robot; no pilot).
CELLS = ("uncluttered", "cluttered", "disinfection", "sampled", "ros1")
FIT_RULES = ("pooled", "per_operator", "both")
ORDERS = ("latin", "random")
PHASES = ("training", "data", "validation")
QUESTIONNAIRES = ("nasa-tlx", "likert")
_TOP = ("format", "task", "cell", "condition", "conditions", "condition_order", "seed", "consent", "fit", "operators", "plans", "phases", "likert")
_PHASE_KEYS = {"training": ("name", "plans", "trials", "order", "break_after", "questionnaires"),
               "data": ("name", "plans", "rounds", "order", "break_after", "questionnaires"),
               "validation": ("name", "levels", "trials", "order", "break_after", "questionnaires")}


@dataclass(frozen=True)
class Phase:
    """One phase of the protocol.

    Attributes
    ----------
    name : {"training", "data", "validation"}
        What the phase is.
    items : tuple
        Plan names (training, data) or level numbers (validation), in the protocol's order; the
        order an operator runs them is counterbalanced (:mod:`vaplan.study.schedule`).
    repeats : int
        Training: trials per operator in all; data: rounds (each plan once per round);
        validation: trials per level.
    order : {"latin", "random"}
        The counterbalancing of :attr:`items` across operators.
    break_after : bool
        A break after the phase.
    questionnaires : tuple of str
        Forms asked after each block (a validation level's trials; a data round; the training).
    """

    name: str
    items: tuple
    repeats: int
    order: str = "latin"
    break_after: bool = False
    questionnaires: tuple[str, ...] = ()


@dataclass(frozen=True)
class LikertItem:
    """A protocol's own questionnaire item, answered 1..``scale``."""

    id: str
    text: str
    scale: int = 7


@dataclass(frozen=True)
class Protocol:
    """A validated ``study.yaml`` (see the module docstring).

    Attributes
    ----------
    task_file : str
        The task graph's file as written (relative to the study directory).
    task : Task
        The task graph.
    cell : str
        Where the trials run.
    condition : str
        The first condition (the only one of a one-condition study).
    seed : int
        Seeds the random counterbalancing and the pilot.
    consent : bool
        Whether an operator needs the consent box ticked to sign in.
    fit : {"pooled", "per_operator", "both"}
        Which fit prices the validation levels.
    operators : tuple of str
        The pseudonymous ids.
    plans : dict of str to tuple of str
        Plan name -> autonomous subtasks.
    phases : tuple of Phase
    likert : tuple of LikertItem
    source : str
        The file the protocol was read from.
    conditions : tuple of str
        Every condition, in the protocol's order; an operator runs every phase under each
        (:mod:`vaplan.study.schedule`), fitted and reported apart.
    condition_order : {"latin", "random"}
        The counterbalancing of the conditions across operators.
    """

    task_file: str
    task: Any = field(repr=False)
    cell: str
    condition: str
    seed: int
    consent: bool
    fit: str
    operators: tuple[str, ...]
    plans: dict
    phases: tuple[Phase, ...]
    likert: tuple[LikertItem, ...] = ()
    source: str = PROTOCOL_FILE
    conditions: tuple[str, ...] = ()
    condition_order: str = "latin"

    def __post_init__(self) -> None:
        if not self.conditions:
            object.__setattr__(self, "conditions", (self.condition,))

    def cell_of(self, condition: str) -> str:
        """The simulated cell a condition runs on: on a picking cell a condition named
        ``uncluttered`` or ``cluttered`` is that layout; otherwise the protocol's cell."""
        if self.cell in ("uncluttered", "cluttered") and condition in ("uncluttered", "cluttered"):
            return condition
        return self.cell

    def phase(self, name: str) -> Phase | None:
        """The phase called ``name`` (None when the protocol has none)."""
        return next((p for p in self.phases if p.name == name), None)

    def to_dict(self) -> dict:
        """The protocol as its YAML mapping."""
        phases = []
        for p in self.phases:
            d: dict[str, Any] = {"name": p.name}
            if p.name == "validation":
                d["levels"] = list(p.items)
                d["trials"] = p.repeats
            else:
                d["plans"] = list(p.items)
                d["rounds" if p.name == "data" else "trials"] = p.repeats
            d["order"] = p.order
            if p.break_after:
                d["break_after"] = True
            if p.questionnaires:
                d["questionnaires"] = list(p.questionnaires)
            phases.append(d)
        cond: dict[str, Any] = ({"condition": self.condition} if len(self.conditions) == 1 else
                                {"conditions": list(self.conditions), "condition_order": self.condition_order})
        out = {"format": FORMAT, "task": self.task_file, "cell": self.cell, **cond, "seed": self.seed, "consent": self.consent, "fit": self.fit, "operators": list(self.operators),
               "plans": {k: list(v) for k, v in self.plans.items()}, "phases": phases}
        if self.likert:
            out["likert"] = [{"id": i.id, "text": i.text, "scale": i.scale} for i in self.likert]
        return out


def _err(source: str, place: str, message: str) -> InputError:
    return InputError(message, source=source, place=place)


def _int(v, source, place, *, low):
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise _err(source, place, f"must be an integer >= {low}, got {v!r}")
    return v


def _choice(v, choices, source, place):
    if v not in choices:
        raise _err(source, place, f"must be one of {', '.join(choices)}, got {v!r}")
    return v


def _id(v, source, place, what):
    if not isinstance(v, str) or not v.strip() or any(c in v for c in " \t\n/\\~"):
        raise _err(source, place, f"{what} must be a non-empty name without blanks, '/', '\\' or '~', got {v!r}")
    return v


def parse_protocol(doc: Any, *, source: str = PROTOCOL_FILE, base: str = ".", task=None) -> Protocol:
    """Validate a ``vaplan-study/1`` mapping (``doc``) and load its task.

    Parameters
    ----------
    doc : mapping
        The parsed YAML.
    source : str, default "study.yaml"
        The file name the errors name.
    base : str, default "."
        The directory ``task`` is relative to.
    task : Task, optional
        The task graph (default: read from the file the protocol names).

    Returns
    -------
    Protocol

    Raises
    ------
    vaplan.errors.InputError
        One line naming ``source`` and the key path.
    """
    if not isinstance(doc, Mapping):
        raise _err(source, "(top)", f"must be a mapping, got {type(doc).__name__}")
    for k in doc:
        if k not in _TOP:
            raise _err(source, str(k), f"unknown key (the keys are {', '.join(_TOP)})")
    if doc.get("format") != FORMAT:
        raise _err(source, "format", f"must be {FORMAT!r}, got {doc.get('format')!r}")
    task_file = doc.get("task")
    if not isinstance(task_file, str) or not task_file:
        raise _err(source, "task", f"must name the task file, got {task_file!r}")
    if task is None:
        from vaplan.errors import VaplanError
        from vaplan.model import load_task, refuse_never_ending_loops

        path = task_file if os.path.isabs(task_file) else os.path.join(base, task_file)
        if not os.path.isfile(path):
            raise _err(source, "task", f"no such file {task_file!r}")
        try:
            task = load_task(path)
            refuse_never_ending_loops(task, source=path)
        except VaplanError as exc:
            raise _err(source, "task", f"{task_file}: {exc}") from None
    cell = _choice(doc.get("cell"), CELLS, source, "cell")
    if "condition" in doc and "conditions" in doc:
        raise _err(source, "conditions", "give condition (one) or conditions (several), not both")
    conds = doc.get("conditions", [doc.get("condition", cell)])
    if "conditions" in doc and (not isinstance(conds, list) or not conds):
        raise _err(source, "conditions", f"must be a non-empty list of conditions, got {conds!r}")
    for j, c in enumerate(conds):
        at = f"conditions[{j}]" if "conditions" in doc else "condition"
        if not isinstance(c, str) or not c:
            raise _err(source, at, f"must be a non-empty text, got {c!r}")
        if c in conds[:j]:
            raise _err(source, at, f"condition {c!r} twice")
    condition = conds[0]
    condition_order = _choice(doc.get("condition_order", "latin"), ORDERS, source, "condition_order")
    seed = _int(doc.get("seed", 0), source, "seed", low=0)
    consent = doc.get("consent", True)
    if not isinstance(consent, bool):
        raise _err(source, "consent", f"must be true or false, got {consent!r}")
    fit = _choice(doc.get("fit", "pooled"), FIT_RULES, source, "fit")
    ops = doc.get("operators")
    if not isinstance(ops, list) or not ops:
        raise _err(source, "operators", f"must be a non-empty list of operator ids, got {ops!r}")
    seen: dict[str, int] = {}
    for i, op in enumerate(ops):
        _id(op, source, f"operators[{i}]", "an operator id")
        if op in seen:
            raise _err(source, f"operators[{i}]", f"operator id {op!r} twice (also operators[{seen[op]}])")
        seen[op] = i
    switchable = set(task.switchable)
    plans_doc = doc.get("plans", {})
    if not isinstance(plans_doc, Mapping):
        raise _err(source, "plans", "must be a mapping of plan name to autonomous subtasks")
    plans: dict[str, tuple[str, ...]] = {}
    for name, subs in plans_doc.items():
        _id(name, source, f"plans.{name}", "a plan name")
        if not isinstance(subs, list):
            raise _err(source, f"plans.{name}", f"must be a list of subtasks, got {subs!r}")
        for j, s in enumerate(subs):
            if s not in switchable:
                raise _err(source, f"plans.{name}[{j}]",
                           f"unknown subtask {s!r} (the task's are {', '.join(task.switchable)})")
        plans[name] = tuple(subs)
    n_levels = len(task.switchable) + 1
    phases_doc = doc.get("phases")
    if not isinstance(phases_doc, list) or not phases_doc:
        raise _err(source, "phases", "must be a non-empty list of phases")
    phases: list[Phase] = []
    for i, ph in enumerate(phases_doc):
        at = f"phases[{i}]"
        if not isinstance(ph, Mapping):
            raise _err(source, at, "must be a mapping")
        name = _choice(ph.get("name"), PHASES, source, f"{at}.name")
        if any(p.name == name for p in phases):
            raise _err(source, f"{at}.name", f"phase {name!r} twice")
        if phases and PHASES.index(name) < PHASES.index(phases[-1].name):
            raise _err(source, f"{at}.name", f"phase {name!r} after {phases[-1].name!r} (the order is "
                                             f"{', '.join(PHASES)})")
        for k in ph:
            if k not in _PHASE_KEYS[name]:
                raise _err(source, f"{at}.{k}", f"unknown key for a {name} phase (its keys are "
                                                f"{', '.join(_PHASE_KEYS[name])})")
        if name == "validation":
            if not any(p.name == "data" for p in phases):
                raise _err(source, f"{at}.name", "a validation phase needs a data phase before it (its levels "
                                                 "come from the data's fit)")
            lv = ph.get("levels", "all")
            if lv == "all":
                items: tuple = tuple(range(n_levels))
            elif isinstance(lv, list):
                for j, x in enumerate(lv):
                    if isinstance(x, bool) or not isinstance(x, int) or not 0 <= x < n_levels:
                        raise _err(source, f"{at}.levels[{j}]", f"the task has no level {x!r} (its VAP+ levels "
                                                                f"are 0..{n_levels - 1})")
                    if x in lv[:j]:
                        raise _err(source, f"{at}.levels[{j}]", f"level {x} twice")
                items = tuple(lv)
            else:
                raise _err(source, f"{at}.levels", f"must be \"all\" or a list of levels, got {lv!r}")
            if not items:
                raise _err(source, f"{at}.levels", "empty phase: no levels")
            repeats = _int(ph.get("trials", 1), source, f"{at}.trials", low=1)
        else:
            pl = ph.get("plans")
            if not isinstance(pl, list):
                raise _err(source, f"{at}.plans", f"must be a list of plan names, got {pl!r}")
            if not pl:
                raise _err(source, f"{at}.plans", "empty phase: no plans")
            for j, x in enumerate(pl):
                if x not in plans:
                    raise _err(source, f"{at}.plans[{j}]",
                               f"unknown plan {x!r} (the plans are {', '.join(plans) or 'none'})")
                if x in pl[:j]:
                    raise _err(source, f"{at}.plans[{j}]", f"plan {x!r} twice")
            items = tuple(pl)
            key = "rounds" if name == "data" else "trials"
            repeats = _int(ph.get(key, 1), source, f"{at}.{key}", low=1)
        order = _choice(ph.get("order", "latin"), ORDERS, source, f"{at}.order")
        brk = ph.get("break_after", False)
        if not isinstance(brk, bool):
            raise _err(source, f"{at}.break_after", f"must be true or false, got {brk!r}")
        qs = ph.get("questionnaires", [])
        if not isinstance(qs, list):
            raise _err(source, f"{at}.questionnaires", f"must be a list, got {qs!r}")
        for j, q in enumerate(qs):
            _choice(q, QUESTIONNAIRES, source, f"{at}.questionnaires[{j}]")
        phases.append(Phase(name, items, repeats, order, brk, tuple(qs)))
    if not any(p.name == "data" for p in phases):
        raise _err(source, "phases", "needs a data phase (the trials that are fitted)")
    likert: list[LikertItem] = []
    lk = doc.get("likert", [])
    if not isinstance(lk, list):
        raise _err(source, "likert", f"must be a list of items, got {lk!r}")
    for j, it in enumerate(lk):
        at = f"likert[{j}]"
        if not isinstance(it, Mapping):
            raise _err(source, at, "must be a mapping with id, text and scale")
        iid = _id(it.get("id"), source, f"{at}.id", "an item id")
        if any(x.id == iid for x in likert):
            raise _err(source, f"{at}.id", f"item id {iid!r} twice")
        text = it.get("text")
        if not isinstance(text, str) or not text.strip():
            raise _err(source, f"{at}.text", f"must be the item's text, got {text!r}")
        likert.append(LikertItem(iid, text, _int(it.get("scale", 7), source, f"{at}.scale", low=2)))
    if any("likert" in p.questionnaires for p in phases) and not likert:
        raise _err(source, "likert", "a phase asks the likert form but the protocol lists no items")
    return Protocol(task_file, task, cell, condition, seed, consent, fit, tuple(ops), plans, tuple(phases),
                    tuple(likert), source, tuple(conds), condition_order)


def load_protocol(directory: str | os.PathLike) -> Protocol:
    """Read and validate ``DIR/study.yaml``.

    Parameters
    ----------
    directory : path
        The study directory.

    Returns
    -------
    Protocol
    """
    import yaml

    d = os.fspath(directory)
    path = os.path.join(d, PROTOCOL_FILE)
    if not os.path.isfile(path):
        raise InputError(f"no {PROTOCOL_FILE} (create one with vaplan study init)", source=d)
    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "(top)"
        raise InputError(f"not YAML: {getattr(exc, 'problem', exc)}", source=path, place=where) from None
    return parse_protocol(doc, source=path, base=d)


def dump_protocol(protocol: Protocol) -> str:
    """The protocol as ``vaplan-study/1`` YAML text.

    Parameters
    ----------
    protocol : Protocol

    Returns
    -------
    str
    """
    import yaml

    return yaml.safe_dump(protocol.to_dict(), sort_keys=False, default_flow_style=None, width=100)


def write_protocol(protocol: Protocol, directory: str | os.PathLike) -> str:
    """Write ``DIR/study.yaml`` (atomically).

    Parameters
    ----------
    protocol : Protocol
    directory : path
        The study directory.

    Returns
    -------
    str
        The file's path.
    """
    from vaplan._files import atomic_write

    path = os.path.join(os.fspath(directory), PROTOCOL_FILE)
    atomic_write(path, f"# A vaplan study protocol (docs/study.md).\n{dump_protocol(protocol)}")
    return path


def plan_name(task, autonomous) -> str:
    """A data plan's name: ``auto``, ``manual`` or ``a_`` and its autonomous subtasks.

    Examples
    --------
    >>> import vaplan
    >>> from vaplan.testing import TOY_TASKS
    >>> t = vaplan.loads_task(TOY_TASKS["chain"])
    >>> plan_name(t, t.switchable), plan_name(t, ()), plan_name(t, t.switchable[:1])
    ('auto', 'manual', 'a_A')
    """
    auto = set(autonomous)
    if auto == set(task.switchable):
        return "auto"
    if not auto:
        return "manual"
    return "a_" + "_".join(s for s in task.switchable if s in auto)


def data_plans(task, *, max_subsets: int = 4096) -> list[tuple[str, ...]]:
    """Plans that together sample every module of ``task`` after each mode of the node before it
    (as Ch. 5's data phase: "internal branches selected such as to uniformly sample all
    transitions"): all-autonomous, all-manual, then greedily the plan covering the most of the
    transitions still unsampled (:func:`vaplan.sim.disinfection.door_experiment.uncovered_transitions`
    is what is left) until no plan adds one.

    Parameters
    ----------
    task : Task
    max_subsets : int, default 4096
        Candidate plans are every subset of the switchable subtasks up to this many (12 subtasks).

    Returns
    -------
    list of tuple of str
    """
    from itertools import combinations

    from vaplan.sim.disinfection.door_experiment import plan_transitions, uncovered_transitions

    sw = tuple(task.switchable)
    chosen: list[tuple[str, ...]] = [sw, ()]
    todo = uncovered_transitions(task, chosen)
    chosen = list(dict.fromkeys(chosen))  # a task without subtasks: one plan
    if not todo:
        return chosen
    cands = []
    for r in range(1, len(sw)):
        for c in combinations(sw, r):
            cands.append(c)
            if len(cands) >= max_subsets:
                break
    cover = {c: plan_transitions(task, c) for c in cands}
    while todo and cands:
        best = max(cands, key=lambda c: (len(cover[c] & todo), -cands.index(c)))
        gain = cover[best] & todo
        if not gain:
            break
        chosen.append(best)
        todo -= gain
    return chosen


def make_protocol(task, task_file: str, *, cell: str, operators: int, training: int = 1, rounds: int = 3,
                  validation_trials: int = 3, levels: list[int] | None = None, seed: int = 0,
                  fit: str = "pooled", conditions: list[str] | None = None) -> Protocol:
    """The protocol ``vaplan study init`` writes: operators ``op1..opN``; training (``training``
    free trials of the all-manual plan, none when 0), the data phase (:func:`data_plans`,
    ``rounds`` rounds, a balanced Latin square), validation (``levels``, default every VAP+ level,
    ``validation_trials`` each, seeded random order, NASA-TLX after each level).

    Parameters
    ----------
    task : Task
    task_file : str
        As written into the protocol.
    cell : str
        One of :data:`CELLS`.
    operators : int
        >= 1.
    training, rounds, validation_trials : int
    levels : list of int, optional
    seed : int, default 0
    fit : str, default "pooled"
    conditions : list of str, optional
        Several conditions (each operator runs the phases under each, Latin-square order); default
        one: the picking cell's layout, else the task's name.

    Returns
    -------
    Protocol
    """
    plans = {plan_name(task, p): tuple(s for s in task.switchable if s in p) for p in data_plans(task)}
    phases: list[dict] = []
    if training:
        phases.append({"name": "training", "plans": ["manual"], "trials": training, "order": "latin"})
    phases.append({"name": "data", "plans": list(plans), "rounds": rounds, "order": "latin", "break_after": True})
    phases.append({"name": "validation", "levels": "all" if levels is None else list(levels),
                   "trials": validation_trials, "order": "random", "questionnaires": ["nasa-tlx"]})
    if not conditions:
        cond: dict[str, Any] = {"condition": cell if cell in ("uncluttered", "cluttered") else task.name or cell}
    elif len(conditions) == 1:
        cond = {"condition": conditions[0]}
    else:
        cond = {"conditions": list(conditions)}
    doc = {"format": FORMAT, "task": task_file, "cell": cell, **cond, "seed": seed, "consent": True, "fit": fit,
           "operators": [f"op{i + 1}" for i in range(operators)],
           "plans": {k: list(v) for k, v in plans.items()}, "phases": phases}
    return parse_protocol(doc, source=PROTOCOL_FILE, task=task)
