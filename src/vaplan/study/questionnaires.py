"""The questionnaires a protocol asks after a block: the NASA-TLX workload form (built in) and the
protocol's own Likert items.

NASA-TLX (Hart & Staveland 1988): six subscales, each rated 0..100 in steps of 5 (the paper form's
21 marks); ``performance`` runs from 0 = perfect to 100 = failure, so on every subscale higher is
more workload. The score stored and reported is the *raw TLX* (RTLX, Hart 2006): the unweighted mean
of the six ratings (the pairwise weighting is left out, as most HRI studies do).

:func:`simulated_answers` is the pilot's stand-in for a person filling the forms (a workload model,
not data): for a block with manual share ``m`` (the share of the task's switchable subtasks the plan
leaves to the operator), time ratio ``r`` (the block's mean trial time over the operator's mean trial
time so far) and failure share ``f`` (the block's trials that did not succeed), the operator's raw TLX
centre is ``c = 10 + 50 m + 15 min(r, 2) + 15 f + o`` with ``o`` the operator's own offset
(normal, sd 8, seeded by the operator's id); every subscale is ``c`` plus its own weighting
(physical and effort lean on ``m``, temporal on ``r``, performance on ``f``) plus normal noise
(sd 5), rounded to the form's steps of 5 and clipped to 0..100. A Likert item is the middle of its
scale plus normal noise (sd 1), rounded and clipped: the model does not know what an item asks.
"""

from __future__ import annotations

from vaplan._checks import reject
from vaplan.errors import InputError

__all__ = ["TLX_SUBSCALES", "TLX_LABELS", "raw_tlx", "check_answers", "form_items", "simulated_answers"]

TLX_SUBSCALES = ("mental", "physical", "temporal", "performance", "effort", "frustration")
#: Each subscale's question and its two ends.
TLX_LABELS = {
    "mental": ("Mental demand: how mentally demanding was the task?", "very low", "very high"),
    "physical": ("Physical demand: how physically demanding was the task?", "very low", "very high"),
    "temporal": ("Temporal demand: how hurried or rushed was the pace of the task?", "very low", "very high"),
    "performance": ("Performance: how successful were you in accomplishing what you were asked to do?",
                    "perfect", "failure"),
    "effort": ("Effort: how hard did you have to work to accomplish your level of performance?",
               "very low", "very high"),
    "frustration": ("Frustration: how insecure, discouraged, irritated, stressed and annoyed were you?",
                    "very low", "very high"),
}


def raw_tlx(ratings: dict[str, float]) -> float:
    """The raw TLX: the mean of the six subscale ratings.

    Parameters
    ----------
    ratings : dict
        Subscale -> rating 0..100.

    Returns
    -------
    float

    Examples
    --------
    >>> raw_tlx({"mental": 50, "physical": 10, "temporal": 40, "performance": 20, "effort": 60, "frustration": 30})
    35.0
    """
    return sum(float(ratings[s]) for s in TLX_SUBSCALES) / len(TLX_SUBSCALES)


def form_items(protocol, form: str) -> list[tuple[str, str, int, int]]:
    """The items of ``form``: ``(item, text, low, high)``."""
    if form == "nasa-tlx":
        return [(s, TLX_LABELS[s][0], 0, 100) for s in TLX_SUBSCALES]
    if form == "likert":
        return [(it.id, it.text, 1, it.scale) for it in protocol.likert]
    raise InputError(f"unknown form {form!r} (nasa-tlx or likert)", place="form")


def check_answers(protocol, form: str, values: dict) -> dict[str, float]:
    """``values`` checked against the form: every item answered, in range (TLX: multiples of 5),
    nothing else; the NASA-TLX answers get their ``raw_tlx``.

    Raises
    ------
    vaplan.errors.InputError
        One line naming the item.
    """
    items = form_items(protocol, form)
    names = {i[0] for i in items}
    for k in values:
        if k not in names and not (form == "nasa-tlx" and k == "raw_tlx"):
            raise InputError(f"unknown item {k!r} (the form's are {', '.join(sorted(names))})", place=f"{form}.{k}")
    out: dict[str, float] = {}
    for name, _text, low, high in items:
        v = values.get(name)
        if v is None or v == "":
            raise InputError("not answered", place=f"{form}.{name}")
        try:
            x = float(v)
        except (TypeError, ValueError):
            reject(v, "", "a number", shown=repr(v), place=f"{form}.{name}")
        if not low <= x <= high or (form == "nasa-tlx" and x % 5) or (form == "likert" and x != int(x)):
            step = "a multiple of 5 " if form == "nasa-tlx" else "an integer "
            reject(v, "", f"{step}in [{low}, {high}]", shown=repr(v), place=f"{form}.{name}")
        out[name] = x
    if form == "nasa-tlx":
        out["raw_tlx"] = raw_tlx(out)
    return out


#: Each subscale's extra weight on (manual share, time ratio, failure share) in the pilot's model.
_TLX_LEAN = {"mental": (0.0, 5.0, 0.0), "physical": (20.0, 0.0, 0.0), "temporal": (0.0, 10.0, 0.0),
             "performance": (-10.0, 0.0, 30.0), "effort": (15.0, 0.0, 0.0), "frustration": (0.0, 0.0, 20.0)}


def simulated_answers(protocol, form: str, *, operator: str, manual_share: float, time_ratio: float,
                      failure_share: float, rng) -> dict[str, float]:
    """A simulated operator's answers to ``form`` after a block (the module docstring's model).

    Parameters
    ----------
    protocol : Protocol
        Its Likert items.
    form : {"nasa-tlx", "likert"}
    operator : str
        Seeds the operator's own offset.
    manual_share, time_ratio, failure_share : float
        The block's manual share (0..1), mean trial time over the operator's mean, share of failed trials.
    rng : random.Random
        The noise.

    Returns
    -------
    dict
        Item -> answer, as :func:`check_answers` takes it.

    Examples
    --------
    >>> import random
    >>> a = simulated_answers(None, "nasa-tlx", operator="op1", manual_share=1.0, time_ratio=1.0,
    ...                       failure_share=0.0, rng=random.Random(0))
    >>> sorted(a) == sorted(TLX_SUBSCALES) and all(v % 5 == 0 and 0 <= v <= 100 for v in a.values())
    True
    """
    import random

    if form == "likert":
        return {it.id: float(min(it.scale, max(1, round((1 + it.scale) / 2 + rng.gauss(0, 1)))))
                for it in protocol.likert}
    if form != "nasa-tlx":
        raise InputError(f"unknown form {form!r} (nasa-tlx or likert)", place="form")
    offset = random.Random(f"vaplan-tlx-{operator}").gauss(0, 8)
    m, r, f = float(manual_share), min(float(time_ratio), 2.0), float(failure_share)
    centre = 10 + 50 * m + 15 * r + 15 * f + offset
    out = {}
    for s in TLX_SUBSCALES:
        wm, wr, wf = _TLX_LEAN[s]
        x = centre + wm * (m - 0.5) + wr * (r - 1) + wf * f + rng.gauss(0, 5)
        out[s] = float(min(100, max(0, 5 * round(x / 5))))
    return out
