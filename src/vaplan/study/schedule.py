"""Counterbalancing and the schedule: which trial each operator runs, in which order.

:func:`balanced_latin_square` is Williams' design: for ``n`` conditions, ``n`` orders (``2n`` when
``n`` is odd, the square and its mirror) in which every condition takes every position equally
often and every condition follows every other equally often (first-order carry-over balanced).
Operator ``i`` (0-based, in the protocol's order) takes row ``i mod rows``. ``random`` shuffles the
phase's items per operator with a seed of its own (the protocol's seed, the phase and the operator).

:func:`schedule` lays out an operator's whole session as :class:`Slot` s: the training trials (the
plans taken in turn), every data round (each plan once, in the operator's order), and every
validation level's block of trials. A slot's trial id is ``<operator>-<phase>-<seq>`` with ``seq``
its place in the operator's session (1-based, three digits).

A protocol with several conditions runs the phases once per condition, the conditions in the
operator's order (a balanced Latin square over the conditions, or seeded random: the protocol's
``condition_order``), each condition's phases in the protocol's order; its blocks are named
``<condition>:<block>`` and every slot carries its condition.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from vaplan._checks import check_int

__all__ = ["balanced_latin_square", "phase_order", "Slot", "schedule", "schedules"]


def balanced_latin_square(n: int) -> list[list[int]]:
    """Williams' balanced Latin square over ``0..n-1``.

    Parameters
    ----------
    n : int
        The number of conditions (>= 1).

    Returns
    -------
    list of list of int
        ``n`` rows for even ``n``, ``2n`` for odd ``n`` > 1.

    Examples
    --------
    >>> balanced_latin_square(4)
    [[0, 1, 3, 2], [1, 2, 0, 3], [2, 3, 1, 0], [3, 0, 2, 1]]
    >>> len(balanced_latin_square(3))
    6
    """
    check_int(n, "n", low=1, error=ValueError)
    first, lo, hi = [0], 1, n - 1
    while len(first) < n:
        first.append(lo)
        lo += 1
        if len(first) < n:
            first.append(hi)
            hi -= 1
    rows = [[(x + r) % n for x in first] for r in range(n)]
    if n % 2 and n > 1:
        rows += [row[::-1] for row in rows]
    return rows


def phase_order(items: tuple, order: str, *, operator_index: int, operator: str, phase: str, seed: int) -> list:
    """The order an operator runs a phase's ``items`` in.

    Parameters
    ----------
    items : tuple
        The phase's plans or levels, in the protocol's order.
    order : {"latin", "random"}
    operator_index : int
        The operator's place in the protocol's list (0-based): the Latin square's row.
    operator, phase : str
        Seed the random order with the protocol's ``seed``.
    seed : int

    Returns
    -------
    list

    Examples
    --------
    >>> phase_order(("a", "b", "c", "d"), "latin", operator_index=1, operator="op2", phase="data", seed=0)
    ['b', 'c', 'a', 'd']
    """
    out = list(items)
    if order == "latin":
        rows = balanced_latin_square(len(out))
        return [out[i] for i in rows[operator_index % len(rows)]]
    rng = random.Random(f"vaplan-study-{seed}-{phase}-{operator}")
    rng.shuffle(out)
    return out


@dataclass(frozen=True)
class Slot:
    """One planned trial of an operator.

    Attributes
    ----------
    trial_id : str
        ``<operator>-<phase>-<seq>``.
    operator, phase : str
    plan : str
        The plan's name (``level<k>`` in validation).
    level : int or None
        The VAP+ level (validation only).
    trial_index : int
        The trial's number of its plan (or level) for the operator within the phase: the data
        round; 1..trials of a validation level; 1..K in training. The simulated operators learn
        over it, and the learning curves are drawn over it.
    seq : int
        The slot's place in the operator's session (1-based).
    block : str
        The block the slot belongs to (``training``, ``data-r<k>``, ``validation-level<k>``);
        questionnaires are asked at a block's end.
    last_of_block : bool
        The block's last trial.
    condition : str or None
        The condition the slot runs under.
    """

    trial_id: str
    operator: str
    phase: str
    plan: str
    level: int | None
    trial_index: int
    seq: int
    block: str
    last_of_block: bool
    condition: str | None = None

    def to_dict(self) -> dict:
        """The slot as a mapping (its fields)."""
        return {"trial_id": self.trial_id, "operator": self.operator, "phase": self.phase, "plan": self.plan,
                "level": self.level, "trial_index": self.trial_index, "seq": self.seq, "block": self.block,
                "last_of_block": self.last_of_block, "condition": self.condition}


def schedule(protocol, operator: str) -> list[Slot]:
    """The operator's session in order (see the module docstring).

    Parameters
    ----------
    protocol : Protocol
    operator : str
        One of ``protocol.operators``.

    Returns
    -------
    list of Slot
    """
    i = protocol.operators.index(operator)
    conds = tuple(protocol.conditions)
    several = len(conds) > 1
    if several:
        conds = tuple(phase_order(conds, protocol.condition_order, operator_index=i, operator=operator,
                                  phase="conditions", seed=protocol.seed))
    raw: list[tuple[str, str, int | None, int, str, str]] = []
    for c in conds:
        pre = f"{c}:" if several else ""
        for ph in protocol.phases:
            order = phase_order(ph.items, ph.order, operator_index=i, operator=operator,
                                phase=f"{c}/{ph.name}" if several else ph.name, seed=protocol.seed)
            if ph.name == "training":
                for k in range(ph.repeats):
                    raw.append(("training", order[k % len(order)], None, k + 1, f"{pre}training", c))
            elif ph.name == "data":
                for r in range(1, ph.repeats + 1):
                    for plan in order:
                        raw.append(("data", plan, None, r, f"{pre}data-r{r}", c))
            else:
                for lv in order:
                    for k in range(1, ph.repeats + 1):
                        raw.append(("validation", f"level{lv}", lv, k, f"{pre}validation-level{lv}", c))
    out = []
    for j, (phase, plan, level, idx, block, c) in enumerate(raw):
        last = j + 1 == len(raw) or raw[j + 1][4] != block
        out.append(Slot(f"{operator}-{phase}-{j + 1:03d}", operator, phase, plan, level, idx, j + 1, block, last, c))
    return out


def schedules(protocol) -> dict[str, list[Slot]]:
    """:func:`schedule` of every operator, in the protocol's order."""
    return {op: schedule(protocol, op) for op in protocol.operators}
