"""Export a plan's model in the PRISM language, for checking in PRISM or Storm.

The plan fixes the mode at every node. The result is a DTMC when every used mode has one outcome group,
else an MDP whose nondeterministic choices are the groups (Models I and II take the cheapest, so the
property to check is the *minimum* expected reward). One module variable ``s`` numbers the nodes in
declaration order; ``s = N`` is an absorbing failure state that collects each group's missing mass
unless the group names ``failure_to``, whose node then receives it (loops and restarts: the model is a
cyclic DTMC/MDP).
The reward structure ``"cost"`` puts on each group's action its expected one-step cost,
``mu + sum p_o c_o + (1 - sum p_o) * failure_cost``, which gives the same expected total reward as
per-outcome costs (PRISM transition rewards cannot depend on the successor).

Check with ``R{"cost"}=? [ F "done" ]`` (DTMC) or ``R{"cost"}min=? [ F "done" ]`` (MDP); Storm
answers ``inf`` where the plan may never finish, as vaplan does. The success probability is
``P=? [ F "goal" ]`` (DTMC).

Which group a mode follows is the engine's one rule (:func:`vaplan.engine.chosen_groups`: the first
group whose value ties the cheapest, relative tolerance ``REL_TIE``), the group the executive runs
and the success probability counts: in an MDP its action is marked ``// followed``, and
``groups="followed"`` exports only those groups, a DTMC whose ``P=? [ F "goal" ]`` is the plan's
success probability as vaplan computes it (the MDP's minimum reward is E(start) either way).
"""

from __future__ import annotations

from collections.abc import Iterable

from vaplan._checks import check_choice
from vaplan.engine import chosen_groups
from vaplan.model import Task
from vaplan.model._task import missing_mass

__all__ = ["to_prism", "prism_property", "to_prism_choice"]


def _num(x: float) -> str:
    return repr(float(x))


GROUPS = ("all", "followed")


def _uses_choice(task: Task, auto: set[str], groups: str = "all") -> bool:
    if check_choice(groups, "groups", GROUPS) == "followed":
        return False
    for n in task.nodes.values():
        m = n.mode_for(n.subtask in auto)
        if m is not None and len(m.groups) > 1:
            return True
    return False


def prism_property(task: Task, autonomous: Iterable[str] = (), *, groups: str = "all") -> str:
    """The property whose value is the plan's expected cost E(start) (Eq. 3.8).

    Parameters
    ----------
    task : Task
        The task.
    autonomous : iterable of str, default ()
        The plan's autonomous subtasks.
    groups : {"all", "followed"}, default "all"
        As in :func:`to_prism`.

    Returns
    -------
    str
        ``R{"cost"}=? [ F "done" ]``, or the ``min`` form for an MDP (see :func:`to_prism`).
    """
    mdp = _uses_choice(task, set(autonomous), groups)
    return 'R{"cost"}min=? [ F "done" ]' if mdp else 'R{"cost"}=? [ F "done" ]'


def to_prism(task: Task, autonomous: Iterable[str] = (), *, groups: str = "all") -> str:
    """The plan's model as PRISM source text (see the module docstring).

    Parameters
    ----------
    task : Task
        The task.
    autonomous : iterable of str, default ()
        The plan's autonomous subtasks.
    groups : {"all", "followed"}, default "all"
        ``"all"``: every group of a mode is a choice (Models I/II, Sec. 3.3), the followed one
        marked. ``"followed"``: only the group :func:`vaplan.engine.chosen_groups` picks.

    Returns
    -------
    str
        A PRISM DTMC (an MDP when a used mode has several groups and ``groups="all"``) whose
        :func:`prism_property` value is the plan's E(start) (Eq. 3.8).
    """
    auto = set(autonomous)
    ids = list(task.nodes)
    idx = {nid: i for i, nid in enumerate(ids)}
    fail = len(ids)
    mdp = _uses_choice(task, auto, groups)
    used = [n.mode_for(n.subtask in auto) for n in task.nodes.values()]
    several = any(m is not None and len(m.groups) > 1 for m in used)
    followed = chosen_groups(task, sorted(auto & set(task.switchable))) if several else {}
    lines = [
        f"// vaplan export of {task.name!r}" + (f" (units: {task.units})" if task.units else ""),
        _plan_line(task, auto),
        f"// check: {prism_property(task, auto, groups=groups)}",
        "mdp" if mdp else "dtmc",
        "",
        "module task",
        f"  s : [0..{fail}] init {idx[task.start]};",
    ]
    rewards = []
    for nid in ids:
        i = idx[nid]
        node = task.nodes[nid]
        mode = node.mode_for(node.subtask in auto)
        lines.append(f"  // {i}: {nid}" + (f" ({node.subtask}: {_which(node, auto)})" if node.subtask else ""))
        if mode is None:
            lines.append(f"  [] s={i} -> 1 : (s'={i});")
            continue
        chosen = followed.get((nid, _which(node, auto)), 0)
        for gi, g in enumerate(mode.groups):
            if not mdp and gi != chosen:
                continue
            action = f"n{i}g{gi}"
            mark = " // followed" if mdp and len(mode.groups) > 1 and gi == chosen else ""
            upd, step = _group(g, mode.cost, idx, fail)
            lines.append(f"  [{action}] s={i} -> {upd};{mark}")
            rewards.append(f"  [{action}] true : {_num(step)};")
    lines.append(f"  // {fail}: failure (absorbing)")
    lines.append(f"  [] s={fail} -> 1 : (s'={fail});")
    lines.append("endmodule")
    return "\n".join(lines + _labels_and_rewards(task, idx, fail, rewards))


def _labels_and_rewards(task: Task, idx: dict[str, int], fail: int, rewards: list[str]) -> list[str]:
    goal_expr = " | ".join(f"s={idx[g]}" for g in task.goals) or "false"
    return ["", f'label "goal" = {goal_expr};', f'label "failed" = s={fail};',
            f'label "done" = {goal_expr} | s={fail};', "", 'rewards "cost"', *rewards, "endrewards", ""]


def _group(g, mode_cost: float, idx: dict[str, int], fail: int) -> tuple[str, float]:
    """One group's PRISM update (its failure mass to ``failure_to`` or the failure state) and its
    expected one-step cost."""
    probs: dict[int, float] = {}
    for o in g.outcomes:
        probs[idx[o.to]] = probs.get(idx[o.to], 0.0) + o.p
    total = sum(probs.values())
    if total > 1.0:
        probs = {k: v / total for k, v in probs.items()}
        total = 1.0
    miss = missing_mass(total)
    if miss > 0.0:
        dest = fail if g.failure_to is None else idx[g.failure_to]
        probs[dest] = probs.get(dest, 0.0) + miss
    elif total < 1.0:  # rounding short of 1 (no failure): the exact distribution
        probs = {k: v / total for k, v in probs.items()}
    upd = " + ".join(f"{_num(p)} : (s'={t})" for t, p in probs.items())
    step = mode_cost + sum(o.p * o.cost for o in g.outcomes) + g.failure_probability * g.failure_cost
    return upd, step


def to_prism_choice(task: Task, *, groups: str = "all") -> str:
    """The whole task as a PRISM MDP in which every subtask's mode is a choice (the module docstring).

    A module ``plan`` first chooses each subtask's mode, one subtask after another (``k`` counts the
    subtasks chosen; ``m<j>`` holds subtask ``j``'s choice, an index into its choices in declaration
    order, :func:`vaplan.model.choices`), before the task's first step; every node of a subtask then
    runs the mode the nearest-degree rule gives it under that choice (:func:`vaplan.model.resolve`),
    each outcome group a choice as in :func:`to_prism`. The choice is made once, before any outcome
    is drawn, because a plan is fixed for the trial: a choice at a subtask's first visit would let a
    scheduler pick the mode from the path that led there, which no plan can. So the MDP's minimum
    expected reward ``R{"cost"}min=? [ F "done" ]`` is the exact optimum over every plan,
    ``vaplan.optimum(task).expected_cost``, and a minimising scheduler's ``pick`` actions name an
    optimal plan. The reachable states are at most (plans x nodes): for small and medium tasks.

    Parameters
    ----------
    task : Task
        The task (two modes or several).
    groups : {"all"}, default "all"
        Every group of a mode a choice, as in :func:`to_prism`. ``"followed"`` is refused: the group
        a mode follows depends on the whole plan, which here is a choice.

    Returns
    -------
    str
        A PRISM MDP whose ``R{"cost"}min=? [ F "done" ]`` is the optimum's E(start) (Eq. 3.8).

    Examples
    --------
    >>> from vaplan.testing import toy_task
    >>> text = to_prism_choice(toy_task())
    >>> text.splitlines()[3]
    'mdp'
    >>> "[pick0_autonomous] k=0 -> 1 : (m0'=1) & (k'=1);" in text
    True
    """
    from vaplan.errors import InputError
    from vaplan.model import choices, resolve

    if check_choice(groups, "groups", GROUPS) == "followed":
        raise InputError("groups 'followed' needs one plan: with every mode a choice, the group a mode "
                         "follows depends on the plan chosen", place="--groups")
    ch = choices(task)
    col = {s: j for j, s in enumerate(ch)}
    K = len(ch)
    ids = list(task.nodes)
    idx = {nid: i for i, nid in enumerate(ids)}
    fail = len(ids)
    ready = f"k={K} & " if K else ""
    picks = ", ".join(f"{s} in {{{', '.join(ms)}}}" for s, ms in ch.items()) or "none"
    lines = [
        f"// vaplan export of {task.name!r}" + (f" (units: {task.units})" if task.units else ""),
        f"// plan: every subtask's mode a choice made at the start: {picks}",
        f"// check: {PROPERTY_MIN}",
        "mdp",
        "",
    ]
    if K:
        lines += ["module plan", f"  k : [0..{K}] init 0;"]
        for s, j in col.items():
            names = ", ".join(f"{v} {m}" for v, m in enumerate(ch[s]))
            lines.append(f"  m{j} : [0..{len(ch[s]) - 1}] init 0; // {s}: {names}")
        for s, j in col.items():
            for v, m in enumerate(ch[s]):
                upd = (f"(m{j}'={v}) & " if v else "") + f"(k'={j + 1})"
                lines.append(f"  [pick{j}_{m}] k={j} -> 1 : {upd};")
        lines += ["endmodule", ""]
    lines += ["module task", f"  s : [0..{fail}] init {idx[task.start]};"]
    rewards: list[str] = []
    for nid in ids:
        i = idx[nid]
        node = task.nodes[nid]
        lines.append(f"  // {i}: {nid}" + (f" ({node.subtask})" if node.subtask else ""))
        if node.is_goal:
            lines.append(f"  [] {ready}s={i} -> 1 : (s'={i});")
            continue
        runs: dict[str, list[int]] = {}  # the mode run -> the choice indices that run it
        if node.subtask in col:
            for v, m in enumerate(ch[node.subtask]):
                runs.setdefault(resolve(task, node, m), []).append(v)
        else:
            runs[next(iter(node.modes))] = []
        for name, values in runs.items():
            mode = node.modes[name]
            when = ""
            if values and len(values) < len(ch[node.subtask or ""]):
                j = col[node.subtask or ""]
                when = " & (" + " | ".join(f"m{j}={v}" for v in values) + ")"
            for gi, g in enumerate(mode.groups):
                action = f"n{i}_{name}_g{gi}"
                upd, step = _group(g, mode.cost, idx, fail)
                lines.append(f"  [{action}] {ready}s={i}{when} -> {upd};")
                rewards.append(f"  [{action}] true : {_num(step)};")
    lines.append(f"  // {fail}: failure (absorbing)")
    lines.append(f"  [] {ready}s={fail} -> 1 : (s'={fail});")
    lines.append("endmodule")
    return "\n".join(lines + _labels_and_rewards(task, idx, fail, rewards))


PROPERTY_MIN = 'R{"cost"}min=? [ F "done" ]'


def _plan_line(task: Task, auto: set[str]) -> str:
    if task.multimode:  # a modes plan's view: every node offers the one mode it runs
        runs: dict[str, list[str]] = {}
        for n in task.nodes.values():
            if n.kind == "assignable":
                runs.setdefault(n.subtask or "", [])
                for m in n.modes:
                    if m not in runs[n.subtask or ""]:
                        runs[n.subtask or ""].append(m)
        pairs = ", ".join(s + "=" + "/".join(ms) for s, ms in runs.items())
        return f"// plan: modes {pairs}"
    return f"// plan: autonomous = [{', '.join(s for s in task.subtasks if s in auto)}]"


def _which(node, auto: set[str]) -> str:
    if node.switchable:
        return "autonomous" if node.subtask in auto else "manual"
    return next(iter(node.modes))
