"""Random task graphs for tests and benchmarks (like ``numpy.testing``: public, but not the core API).

:func:`random_task_dict` builds a ``vaplan/1`` mapping of a random DAG (with loops on request);
:func:`random_layered_dict` a layered graph at scale (:func:`write_layered_json` streams one to a
file); :func:`random_chain_task` a chain-like task with a chosen subtask layout and
:func:`annotated` fitted-looking annotations on it (for the analysis tools); :func:`tasks` is a
Hypothesis strategy of small random tasks; :func:`toy_task` is a small named task for examples,
docstrings and warm-ups (the README's pick, a three-step chain, a fitted task).
"""

from __future__ import annotations

import numpy as np

__all__ = ["random_task_dict", "random_layered_dict", "random_chain_task", "annotated", "tasks", "toy_task",
           "TOY_TASKS", "random_modes_dict", "modes_tasks", "GRADED_MODES"]

#: The modes :func:`random_modes_dict` declares by default: two degrees shared by two modes each, so
#: the nearest-degree rule meets ties.
GRADED_MODES = {"manual": 0.0, "assisted": 0.5, "confirm": 0.5, "autonomous": 1.0, "autonomous_b": 1.0}


def _outcomes(rng: np.random.Generator, targets: list[str], k: int, *, full: bool) -> list[dict]:
    tos = list(rng.choice(targets, size=k, replace=True))
    ps = rng.dirichlet(np.ones(k)) * (1.0 if full else rng.uniform(0.3, 1.0))
    out = []
    for t, p in zip(tos, ps, strict=True):
        p = float(max(round(float(p), 6), 1e-6))
        o: dict = {"to": str(t), "p": p}
        if rng.random() < 0.3:
            o["cost"] = round(float(rng.uniform(0, 5)), 3)
        out.append(o)
    total = sum(o["p"] for o in out)
    if total > 1.0:
        for o in out:
            o["p"] = o["p"] / total * (1 - 1e-12)
    return out


def _mode(rng: np.random.Generator, targets: list[str], *, max_out: int, group_prob: float) -> dict:
    m: dict = {"cost": round(float(rng.uniform(0, 20)), 3)}
    if rng.random() < group_prob:
        m["groups"] = []
        for _ in range(int(rng.integers(1, 3)) + 1):
            g = {"next": _outcomes(rng, targets, int(rng.integers(1, max_out + 1)), full=rng.random() < 0.3)}
            g["failure_cost"] = round(float(rng.uniform(0, 50)), 3)
            m["groups"].append(g)
    else:
        m["next"] = _outcomes(rng, targets, int(rng.integers(1, max_out + 1)), full=rng.random() < 0.3)
        m["failure_cost"] = round(float(rng.uniform(0, 50)), 3)
    return m


def random_task_dict(
    seed: int | np.random.Generator,
    *,
    n_nodes: int = 12,
    n_subtasks: int = 5,
    max_out: int = 3,
    group_prob: float = 0.2,
    single_mode_prob: float = 0.1,
    fixed_prob: float = 0.1,
    loop_prob: float = 0.0,
) -> dict:
    """A random ``vaplan/1`` task as a mapping.

    Node ``n{i}`` only leads to higher-numbered nodes, the last node is a goal, subtasks ``s{j}``
    label nodes at random (so they repeat). With ``loop_prob > 0`` the graph gets loops: each
    group's failure goes, with that probability, to a node at or before its own (``failure_to``:
    a retry or a restart), and each outcome, with half that probability, back to such a node.
    (The acyclic part is the same graph as with ``loop_prob=0``.)

    Parameters
    ----------
    seed : int or numpy.random.Generator
        The seed or generator.
    n_nodes : int, default 12
        Nodes, the goal included.
    n_subtasks : int, default 5
        Subtasks declared.
    max_out : int, default 3
        Outcomes per group at most.
    group_prob : float, default 0.2
        Probability a mode has several outcome groups (two or three).
    single_mode_prob : float, default 0.1
        Probability a node has one mode only.
    fixed_prob : float, default 0.1
        Probability a node is a fixed step.
    loop_prob : float, default 0.0
        Probability of a looping failure or outcome (see above).

    Returns
    -------
    dict
        A document :func:`vaplan.model.parse_task` accepts.

    Examples
    --------
    >>> from vaplan.model import parse_task
    >>> from vaplan.testing import random_task_dict
    >>> len(parse_task(random_task_dict(0, n_nodes=6), warn=False).nodes)
    6
    """
    rng = np.random.default_rng(seed)
    ids = [f"n{i}" for i in range(n_nodes)]
    subs = [f"s{j}" for j in range(n_subtasks)]
    nodes: dict = {}
    for i, nid in enumerate(ids):
        later = ids[i + 1:]
        if not later:
            nodes[nid] = {"goal": True}
            continue
        r = rng.random()
        if r < fixed_prob:
            nodes[nid] = {"fixed": _mode(rng, later, max_out=max_out, group_prob=group_prob)}
            continue
        node: dict = {"subtask": str(rng.choice(subs))}
        modes = ["autonomous", "manual"]
        if rng.random() < single_mode_prob:
            modes = [modes[int(rng.integers(2))]]
        for mname in modes:
            node[mname] = _mode(rng, later, max_out=max_out, group_prob=group_prob)
        nodes[nid] = node
    if loop_prob > 0:
        _add_loops(np.random.default_rng([int(rng.integers(2**32)), 1]), ids, nodes, loop_prob)
    return {"format": "vaplan/1", "name": "random", "start": ids[0],
            "subtasks": {s: f"subtask {s}" for s in subs}, "nodes": nodes}


def random_modes_dict(seed: int | np.random.Generator, *, modes: dict[str, float] | None = None,
                      n_nodes: int = 10, n_subtasks: int = 4, max_out: int = 3, group_prob: float = 0.2,
                      fixed_prob: float = 0.1, loop_prob: float = 0.0) -> dict:
    """A random ``vaplan/1`` task with modes of its own (``modes``, default :data:`GRADED_MODES`):
    each assignable node offers a random non-empty subset of them (the graph as
    :func:`random_task_dict` draws it).

    Parameters
    ----------
    seed : int or numpy.random.Generator
        The seed or generator.
    modes : dict of str to float, optional
        The declared modes (default :data:`GRADED_MODES`).
    n_nodes, n_subtasks, max_out, group_prob, fixed_prob, loop_prob : int or float
        As :func:`random_task_dict`.

    Returns
    -------
    dict
        A document :func:`vaplan.model.parse_task` accepts.

    Examples
    --------
    >>> from vaplan.model import parse_task
    >>> from vaplan.testing import random_modes_dict
    >>> parse_task(random_modes_dict(0), warn=False).multimode
    True
    """
    rng = np.random.default_rng(seed)
    modes = dict(GRADED_MODES if modes is None else modes)
    doc = random_task_dict(rng, n_nodes=n_nodes, n_subtasks=n_subtasks, max_out=max_out, group_prob=group_prob,
                           single_mode_prob=0.0, fixed_prob=fixed_prob)
    ids = list(doc["nodes"])
    names = list(modes)
    for i, nid in enumerate(ids):
        node = doc["nodes"][nid]
        if "subtask" not in node:
            continue
        later = ids[i + 1:]
        k = int(rng.integers(1, len(names) + 1))
        offered = sorted(rng.choice(len(names), size=k, replace=False).tolist())
        for key in ("autonomous", "manual"):
            node.pop(key)
        for j in offered:
            node[names[j]] = _mode(rng, later, max_out=max_out, group_prob=group_prob)
    if loop_prob > 0:
        _add_loops(np.random.default_rng([int(rng.integers(2**32)), 1]), ids, doc["nodes"], loop_prob,
                   keys=("fixed", *names))
    doc["modes"] = modes
    return doc


def _add_loops(rng: np.random.Generator, ids: list[str], nodes: dict, loop_prob: float,
               keys: tuple[str, ...] = ("fixed", "autonomous", "manual")) -> None:
    for i, nid in enumerate(ids):
        node = nodes[nid]
        for key in keys:
            m = node.get(key)
            if m is None:
                continue
            for g in m.get("groups", [m]):
                if rng.random() < loop_prob:
                    g["failure_to"] = ids[int(rng.integers(i + 1))]
                for o in g["next"]:
                    if rng.random() < loop_prob / 2:
                        o["to"] = ids[int(rng.integers(i + 1))]


def random_layered_dict(
    seed: int,
    *,
    n_nodes: int,
    width: int = 1000,
    n_subtasks: int = 100,
    out_degree: float = 4.5,
    repeat: bool = True,
) -> dict:
    """A layered random DAG at scale, as a ``vaplan/1`` mapping.

    ``n_nodes`` in layers of ``width``, each mode one group whose outcomes go to the next layer (a
    Poisson-ish count around ``out_degree / 2`` per mode, so about ``out_degree`` outcomes per
    node), a goal layer at the end.

    Parameters
    ----------
    seed : int
        The seed.
    n_nodes : int
        Nodes in all.
    width : int, default 1000
        Nodes per layer.
    n_subtasks : int, default 100
        Subtasks declared (with ``repeat``).
    out_degree : float, default 4.5
        Mean outcomes per node.
    repeat : bool, default True
        Subtasks label many nodes; ``False`` gives every node its own subtask.

    Returns
    -------
    dict
        A document :func:`vaplan.model.parse_task` accepts.
    """
    rng = np.random.default_rng(seed)
    n_layers = max(2, n_nodes // width)
    layers = [[f"v{li}_{j}" for j in range(width)] for li in range(n_layers - 1)]
    layers.append(["goal"])
    subs = [f"s{j}" for j in range(n_subtasks)] if repeat else []
    nodes: dict = {}
    per_mode = out_degree / 2
    k_all = np.maximum(1, rng.poisson(per_mode - 1, size=(n_nodes, 2)) + 1)
    costs = np.round(rng.uniform(0, 20, size=(n_nodes, 2)), 3)
    idx = 0
    for li, layer in enumerate(layers[:-1]):
        nxt = layers[li + 1]
        for nid in layer:
            node: dict = {}
            if repeat:
                node["subtask"] = subs[int(rng.integers(len(subs)))]
            else:
                node["subtask"] = f"s{idx}"
                subs.append(f"s{idx}")
            for mi, mname in enumerate(("autonomous", "manual")):
                k = int(k_all[idx, mi])
                tos = rng.integers(0, len(nxt), size=k)
                ps = rng.dirichlet(np.ones(k)) * rng.uniform(0.5, 0.99)
                node[mname] = {
                    "cost": float(costs[idx, mi]),
                    "next": [{"to": nxt[t], "p": float(round(p, 9)) or 1e-9} for t, p in zip(tos, ps, strict=True)],
                    "failure_cost": 30.0,
                }
            nodes[nid] = node
            idx += 1
    nodes["goal"] = {"goal": True}
    doc = {"format": "vaplan/1", "name": f"layered-{n_nodes}", "start": "S",
           "subtasks": {s: "" for s in subs}, "nodes": {}}
    doc["nodes"]["S"] = {"fixed": {"next": [{"to": layers[0][j], "p": 1.0 / width} for j in range(width)]}}
    doc["nodes"].update(nodes)
    return doc


def tasks(*, max_nodes: int = 9, max_subtasks: int = 4, group_prob: float = 0.2, loop_prob: float = 0.0):
    """Hypothesis strategy of small random tasks (validated :class:`~vaplan.model.Task` objects).

    Parameters
    ----------
    max_nodes : int, default 9
        Nodes at most.
    max_subtasks : int, default 4
        Subtasks at most.
    group_prob : float, default 0.2
        Probability a mode has several outcome groups (two or three).
    loop_prob : float, default 0.0
        Probability of loops (see :func:`random_task_dict`).

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        A strategy drawing :class:`~vaplan.model.Task` objects.
    """
    from hypothesis import strategies as st

    from vaplan.model import parse_task

    @st.composite
    def build(draw):
        seed = draw(st.integers(0, 2**32 - 1))
        n = draw(st.integers(2, max_nodes))
        k = draw(st.integers(1, max_subtasks))
        doc = random_task_dict(seed, n_nodes=n, n_subtasks=k, group_prob=group_prob, loop_prob=loop_prob)
        return parse_task(doc, source=f"random(seed={seed}, n={n}, k={k})", warn=False)

    return build()


def modes_tasks(*, max_nodes: int = 8, max_subtasks: int = 3, group_prob: float = 0.2, loop_prob: float = 0.0,
                modes: dict[str, float] | None = None):
    """Hypothesis strategy of small random tasks with modes of their own (:func:`random_modes_dict`).

    Parameters
    ----------
    max_nodes, max_subtasks, group_prob, loop_prob : float
        As :func:`tasks`.
    modes : dict of str to float, optional
        As :func:`random_modes_dict`.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        A strategy drawing :class:`~vaplan.model.Task` objects.
    """
    from hypothesis import strategies as st

    from vaplan.model import parse_task

    @st.composite
    def build(draw):
        seed = draw(st.integers(0, 2**32 - 1))
        n = draw(st.integers(2, max_nodes))
        k = draw(st.integers(1, max_subtasks))
        doc = random_modes_dict(seed, modes=modes, n_nodes=n, n_subtasks=k, group_prob=group_prob,
                                loop_prob=loop_prob)
        return parse_task(doc, source=f"random_modes(seed={seed}, n={n}, k={k})", warn=False)

    return build()


def write_layered_json(path, *, n_nodes: int, width: int = 1000, n_subtasks: int = 100,
                       out_degree: float = 4.5, seed: int = 0, nodes_per_subtask: int | None = None,
                       band: int = 3, retry: float = 0.0, restart: float = 0.0, groups: int = 1) -> dict:
    """Stream a :func:`random_layered_dict`-shaped task straight to a JSON file (for graphs of a
    million nodes, where building the dict first is slow). Returns a small summary.

    By default every node is assignable and labelled by a random subtask. With
    ``nodes_per_subtask=k``, each subtask labels ``k`` nodes placed within ``band`` consecutive layers
    (a subtask applicable at a few nearby stages, as in thesis Fig. 6.2) and every other node is a
    fixed step. With ``retry`` / ``restart``, that fraction of the modes sends its failure back
    (``failure_to``, failure cost 5 instead of 30): a retry to the node itself or to a node of the
    previous layer, a restart to the start. With ``groups > 1`` every mode has that many outcome groups
    (Models I/II): the first is the one-group task's (with its failure as above), the others drawn
    alike (to other targets, failure costs 10-50).
    """
    extra = np.random.default_rng([seed, 7])
    rng = np.random.default_rng(seed)
    n_layers = max(2, n_nodes // width)
    n_real = (n_layers - 1) * width
    k = np.maximum(1, rng.poisson(out_degree / 2 - 1, size=(n_real, 2)) + 1)
    costs = np.round(rng.uniform(0, 20, size=(n_real, 2)), 3)
    sub = rng.integers(0, n_subtasks, size=n_real)
    if nodes_per_subtask is not None:
        sub = np.full(n_real, -1)
        for s_ in range(n_subtasks):
            first = int(s_ * (n_layers - 1 - band) / max(1, n_subtasks - 1)) if n_layers - 1 > band else 0
            for _ in range(nodes_per_subtask):
                for _try in range(100):
                    li = first + int(rng.integers(min(band, n_layers - 1)))
                    cand = li * width + int(rng.integers(width))
                    if sub[cand] < 0:
                        sub[cand] = s_
                        break
    total_k = int(k.sum())
    tos = rng.integers(0, width, size=total_k)
    raw = rng.uniform(0.05, 1.0, size=total_k)
    scale = rng.uniform(0.5, 0.99, size=(n_real, 2))
    loop_rng = np.random.default_rng([seed, 1])  # the acyclic part is the same graph as without loops
    kind = loop_rng.random((n_real, 2))
    back = loop_rng.integers(-1, width, size=(n_real, 2))  # -1: the node itself
    pos = 0
    n_out = 0
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(f'{{"format":"vaplan/1","name":"layered-{n_nodes}","units":"s","start":"S","subtasks":{{')
        fh.write(",".join(f'"s{j}":""' for j in range(n_subtasks)))
        fh.write('},"nodes":{"S":{"fixed":{"next":[')
        fh.write(",".join(f'{{"to":"v0_{j}","p":{1.0 / width!r}}}' for j in range(width)))
        fh.write("]}}")
        idx = 0
        for li in range(n_layers - 1):
            last = li == n_layers - 2
            for j in range(width):
                parts = []
                for mi, mname in enumerate(("autonomous", "manual")):
                    kk = int(k[idx, mi])
                    r = raw[pos:pos + kk]
                    ps = r / r.sum() * scale[idx, mi]
                    if last:
                        outs = ",".join(f'{{"to":"goal","p":{p:.9f}}}' for p in ps)
                    else:
                        outs = ",".join(f'{{"to":"v{li + 1}_{t}","p":{p:.9f}}}' for t, p in zip(tos[pos:pos + kk], ps, strict=True))
                    pos += kk
                    n_out += kk
                    fail = '"failure_cost":30'
                    if kind[idx, mi] < retry:
                        b = back[idx, mi]
                        fail = f'"failure_cost":5,"failure_to":"{f"v{li - 1}_{b}" if li and b >= 0 else f"v{li}_{j}"}"'
                    elif kind[idx, mi] < retry + restart:
                        fail = '"failure_cost":5,"failure_to":"S"'
                    if groups == 1:
                        parts.append(f'"{mname}":{{"cost":{costs[idx, mi]},"next":[{outs}],{fail}}}')
                        continue
                    gs = [f'{{"next":[{outs}],{fail}}}']
                    for _ in range(groups - 1):
                        ps2 = extra.dirichlet(np.ones(kk)) * extra.uniform(0.5, 0.99)
                        t2 = extra.integers(0, width, size=kk)
                        outs2 = ",".join(f'{{"to":"{"goal" if last else f"v{li + 1}_{t}"}","p":{p:.9f}}}'
                                         for t, p in zip(t2, ps2, strict=True))
                        gs.append(f'{{"next":[{outs2}],"failure_cost":{round(float(extra.uniform(10, 50)), 3)}}}')
                        n_out += kk
                    parts.append(f'"{mname}":{{"cost":{costs[idx, mi]},"groups":[{",".join(gs)}]}}')
                if sub[idx] < 0:
                    fh.write(f',"v{li}_{j}":{{"fixed":{parts[0].split(":", 1)[1]}}}')
                else:
                    fh.write(f',"v{li}_{j}":{{"subtask":"s{sub[idx]}",{",".join(parts)}}}')
                idx += 1
        fh.write(',"goal":{"goal":true}}}\n')
    return {"nodes": n_real + 2, "outcomes": n_out + width}


def _chain_mode(rng: np.random.Generator, i: int, n: int, window: int, grouped: bool, scale: float) -> dict:
    def next_list() -> list[dict]:
        targets = [f"n{i + 1}" if i + 1 < n else "G"]
        for _ in range(int(rng.integers(0, 3))):
            j = int(rng.integers(i + 1, min(i + window, n) + 1))
            t = f"n{j}" if j < n else "G"
            if t not in targets:
                targets.append(t)
        ps = rng.dirichlet(np.ones(len(targets) + 1))
        succ = float(rng.uniform(0.3, 0.98))
        ps = ps[:-1] / ps[:-1].sum() * succ
        return [{"to": t, "p": round(float(p), 6) or 1e-6, "cost": round(float(rng.uniform(0, 1) * scale), 4)}
                for t, p in zip(targets, ps, strict=True)]

    cost = round(float(rng.uniform(1, 10) * scale), 4)
    if grouped:
        return {"cost": cost, "groups": [{"next": next_list(), "failure_cost": round(float(rng.uniform(5, 60) * scale), 4)}
                                         for _ in range(2)]}
    return {"cost": cost, "next": next_list(), "failure_cost": round(float(rng.uniform(5, 60) * scale), 4)}


def random_chain_task(n_nodes: int, k: int, *, seed: int = 0, window: int = 5, switchable_fraction: float = 1.0,
                      one_node_per_subtask: bool = False, grouped_fraction: float = 0.0, scale: float = 1.0):
    """A random chain-like task with ``n_nodes`` non-goal nodes and ``k`` switchable subtasks.

    Node ``n{i}`` always reaches ``n{i+1}`` (so every node is reachable from ``n0``) and may reach up
    to two more nodes within ``window`` positions ahead; the last nodes reach the goal ``G``.
    Switchable nodes carry one of ``k`` subtasks; the others are fixed steps. The task is a pure
    function of the arguments, validated by :func:`vaplan.parse_task`.

    Parameters
    ----------
    n_nodes, k : int
        Size. ``k <= n_nodes``.
    seed : int
        Seed of the NumPy generator (the task is a pure function of the arguments).
    window : int
        How far ahead (in node index) an outcome may jump.
    switchable_fraction : float
        Fraction of nodes offering both modes (at least ``k``); the rest are fixed steps.
    one_node_per_subtask : bool
        Give each subtask exactly one switchable node (the Bellman-decomposable case of
        :func:`vaplan.optimum`); otherwise subtasks label several nodes.
    grouped_fraction : float
        Fraction of modes written with two outcome ``groups`` (Models I/II).
    scale : float
        Every cost multiplied by this (e.g. one operator slower than another).

    Returns
    -------
    Task
        The validated task.

    Examples
    --------
    >>> from vaplan.testing import random_chain_task
    >>> len(random_chain_task(8, 3, seed=1).switchable)
    3
    """
    from vaplan.model import parse_task

    if not 1 <= k <= n_nodes:
        raise ValueError("need 1 <= k <= n_nodes")
    rng = np.random.default_rng(seed)
    n_sw = k if one_node_per_subtask else max(k, int(round(switchable_fraction * n_nodes)))
    sw_nodes = set(rng.choice(n_nodes, size=n_sw, replace=False).tolist())
    labels = list(range(k)) + ([] if one_node_per_subtask else rng.integers(0, k, n_sw - k).tolist())
    rng.shuffle(labels)
    label_of = dict(zip(sorted(sw_nodes), labels, strict=True))
    nodes: dict[str, dict] = {}
    for i in range(n_nodes):
        g = lambda: bool(rng.random() < grouped_fraction)  # noqa: E731
        if i in label_of:
            nodes[f"n{i}"] = {
                "subtask": f"P{label_of[i]}",
                "autonomous": _chain_mode(rng, i, n_nodes, window, g(), scale),
                "manual": _chain_mode(rng, i, n_nodes, window, g(), scale),
            }
        else:
            nodes[f"n{i}"] = {"fixed": _chain_mode(rng, i, n_nodes, window, g(), scale)}
    nodes["G"] = {"goal": True}
    doc = {
        "format": "vaplan/1",
        "name": f"random {n_nodes} nodes, K={k}, seed {seed}",
        "units": "s",
        "start": "n0",
        "subtasks": {f"P{j}": f"subtask {j}" for j in range(k)},
        "nodes": nodes,
    }
    return parse_task(doc, source=f"<random_chain_task seed={seed}>")


def annotated(task, *, n: int = 20, spread: float = 0.2):
    """``task`` with fitted-looking annotations on every mode.

    Parameters
    ----------
    task : Task
        The task.
    n : int, default 20
        The execution count written on every mode.
    spread : float, default 0.2
        The ``cost_ci`` written around every cost: ``cost * (1 -+ spread)``.

    Returns
    -------
    Task
        The annotated task (what :func:`vaplan.analysis.uncertainty` samples).

    Examples
    --------
    >>> from vaplan.testing import annotated, toy_task
    >>> annotated(toy_task()).nodes["find"].modes["manual"].annotations["n"]
    20
    """
    from vaplan.model import parse_task, task_to_dict

    d = task_to_dict(task)
    for node in d["nodes"].values():
        for m in node.values():
            if isinstance(m, dict) and ("next" in m or "groups" in m):
                c = m.get("cost", 0)
                m["n"] = n
                m["cost_ci"] = [c * (1 - spread), c * (1 + spread)]
    return parse_task(d, source=task.source)


#: The YAML text of each toy task, by name (``pick``: the README tutorial; ``chain``: three steps,
#: one fixed, with a manual branch; ``fitted``: a repeated subtask and fit annotations, ``n``,
#: ``p_ci``, ``cost_ci``, for the posterior of :func:`vaplan.analysis.uncertainty`).
TOY_TASKS: dict[str, str] = {
    "pick": """\
format: vaplan/1
name: Pick
units: s
start: S
subtasks:
  locate: Find the object
  grasp: Grasp and lift
nodes:
  S: {fixed: {next: [{to: find, p: 1}]}}
  find:
    subtask: locate
    autonomous: {cost: 2, next: [{to: take, p: 0.9}], failure_cost: 15, failure_to: S}
    manual: {cost: 6, next: [{to: take, p: 0.99}], failure_cost: 15, failure_to: S}
  take:
    subtask: grasp
    autonomous: {cost: 1, next: [{to: G, p: 0.6}], failure_cost: 15, failure_to: S}
    manual: {cost: 5, next: [{to: G, p: 0.97}], failure_cost: 15, failure_to: S}
  G: {goal: true}
""",
    "chain": """\
format: vaplan/1
name: two-step chain
units: s
start: S
subtasks: {A: first step, B: second step}
nodes:
  S: {fixed: {cost: 1, next: [{to: a, p: 1}]}}
  a:
    subtask: A
    autonomous: {cost: 5, next: [{to: b, p: 0.7}], failure_cost: 20}
    manual: {cost: 8, next: [{to: b, p: 0.6, cost: 0.5}], failure_cost: 10}
  b:
    subtask: B
    autonomous: {cost: 3, next: [{to: G, p: 0.8}], failure_cost: 15}
    manual: {cost: 4, next: [{to: G, p: 0.5}, {to: c, p: 0.4}], failure_cost: 12}
  c: {fixed: {cost: 2, next: [{to: G, p: 0.9}], failure_cost: 5}}
  G: {goal: true}
""",
    "fitted": """\
format: vaplan/1
name: fitted
start: a
subtasks: {P1: one, P2: two}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.9, p_ci: [0.8, 0.95]}], failure_cost: 10, n: 20},
      manual: {cost: 5, cost_ci: [4, 6], next: [{to: b, p: 1}]}}
  b: {subtask: P2, autonomous: {cost: 1, next: [{to: c, p: 0.7}, {to: g, p: 0.2}], failure_cost: 8, n: 10},
      manual: {cost: 3, next: [{to: c, p: 1}]}}
  c: {subtask: P1, autonomous: {cost: 1, next: [{to: g, p: 0.8}], failure_cost: 5},
      manual: {cost: 2, next: [{to: g, p: 1}]}}
  g: {goal: true}
""",
}


def toy_task(name: str = "pick"):
    """A small named :class:`~vaplan.model.Task` for examples, docstrings and tests.

    Parameters
    ----------
    name : {"pick", "chain", "fitted"}
        ``pick`` is the README tutorial's two-subtask pick; ``chain`` a three-step chain;
        ``fitted`` carries fit annotations.

    Returns
    -------
    Task
        The validated task.

    Raises
    ------
    vaplan.errors.InputError
        For an unknown name.

    Examples
    --------
    >>> import vaplan
    >>> from vaplan.testing import toy_task
    >>> task = toy_task("pick")
    >>> task.switchable
    ('locate', 'grasp')
    >>> round(vaplan.expected_cost(task, autonomous=["locate"]).expected_cost, 3)
    9.628
    """
    from vaplan.errors import InputError
    from vaplan.model import loads_task

    if name not in TOY_TASKS:
        raise InputError(f"unknown toy task {name!r} (choices: {', '.join(TOY_TASKS)})")
    return loads_task(TOY_TASKS[name], source=f"<toy task {name}>")
