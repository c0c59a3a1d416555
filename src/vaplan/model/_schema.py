"""The JSON Schema of ``vaplan/1`` (draft 2020-12), built from the validator's own tables.

The keys of each object and the annotations come from :data:`~vaplan.model._validate.SCHEMA` and
:data:`~vaplan.model._validate.ANNOTATIONS`; each key's value is one entry of :data:`VALUES` (a
key of the validator without an entry here, or an entry for a key it does not know, is an error
when the schema is built, so the two cannot drift). The rules across keys that the validator
checks in code (a node is a goal, a fixed step or assignable; a mode has ``next`` or ``groups``;
no ``failure_cost`` beside ``groups``) are written here as ``oneOf``/``not``.

What a schema cannot say, the validator still checks: that ``to``, ``start``, ``failure_to`` and
``subtask`` name declared nodes and subtasks, that a group's probabilities sum to at most 1, that
no loop traps every plan. The schema is for editors (completion, hover, early errors); ``vaplan
check`` is the judge.
"""

from __future__ import annotations

from typing import Any

from vaplan.model._task import AUTONOMOUS, MANUAL
from vaplan.model._validate import ANNOTATIONS, FORMAT, MODE_NAME, NODE_KEYWORDS, SCHEMA

__all__ = ["json_schema", "VALUES", "SCHEMA_URI"]

SCHEMA_URI = "https://json-schema.org/draft/2020-12/schema"

_ID = {"anyOf": [{"type": "string", "minLength": 1}, {"type": "integer"}],
       "description": "an id: a non-empty string (YAML integers such as 1 are read as strings)"}
_TEXT = {"type": ["string", "number"]}
_COST = {"type": "number", "minimum": 0}
_INTERVAL = {"type": "array", "items": {"type": "number", "minimum": 0}, "minItems": 2, "maxItems": 2,
             "description": "[low, high], low <= high"}


def _ref(name: str) -> dict:
    return {"$ref": f"#/$defs/{name}"}


#: The value of every key of :data:`~vaplan.model._validate.SCHEMA`, per object kind, and of every
#: annotation kind of :data:`~vaplan.model._validate.ANNOTATIONS`.
VALUES: dict[str, dict[str, dict]] = {
    "task": {
        "format": {"const": FORMAT, "description": "the format's version"},
        "name": {**_TEXT, "description": "the task's name"},
        "units": {"type": ["string", "number", "null"], "description": "cost-unit label, e.g. s"},
        "modes": {"type": "object", "minProperties": 1,
                  "propertyNames": {"pattern": MODE_NAME.pattern, "not": {"enum": [*NODE_KEYWORDS, "fixed"]}},
                  "additionalProperties": {"type": "number", "minimum": 0, "maximum": 1},
                  "description": "mode name -> autonomy degree in [0, 1]; declaration order is the tie order "
                                 "(default {manual: 0, autonomous: 1})"},
        "contexts": {"type": "object", "minProperties": 1, "additionalProperties": _ref("context"),
                     "description": "scene name -> its probability and parameter changes; the p sum to 1"},
        "start": {**_ID, "description": "the start node's id"},
        "subtasks": {"type": "object", "additionalProperties": {"type": ["string", "number", "null"]},
                     "description": "subtask id -> description; declaration order is the tie-break order"},
        "nodes": {"type": "object", "minProperties": 1, "additionalProperties": _ref("node"),
                  "description": "node id -> node"},
    },
    "node": {
        "goal": {"const": True, "description": "terminal success, E = 0"},
        "fixed": {**_ref("mode"), "description": "a step no plan assigns (e.g. the start state)"},
        "subtask": {**_ID, "description": "the subtask this assignable node belongs to"},
        AUTONOMOUS: {**_ref("mode"), "description": "the robot's module"},
        MANUAL: {**_ref("mode"), "description": "the operator's module"},
    },
    "mode": {
        "cost": {**_COST, "description": "the module cost mu, paid whenever the module runs (default 0)"},
        "next": {"type": "array", "items": _ref("outcome"),
                 "description": "one outcome group (Model III); the missing mass 1 - sum(p) fails"},
        "failure_cost": {**_COST, "description": "paid by the failure mass (default 0)"},
        "failure_to": {**_ID, "description": "where the failure mass continues (default: it ends the task)"},
        "groups": {"type": "array", "minItems": 1, "items": _ref("group"),
                   "description": "alternative outcome groups, the cheapest taken (Models I and II)"},
    },
    "group": {
        "next": {"type": "array", "items": _ref("outcome"), "description": "the group's outcomes"},
        "failure_cost": {**_COST, "description": "paid by the failure mass (default 0)"},
        "failure_to": {**_ID, "description": "where the failure mass continues (default: it ends the task)"},
    },
    "outcome": {
        "to": {**_ID, "description": "the successor node"},
        "p": {"type": "number", "exclusiveMinimum": 0, "maximum": 1, "description": "probability, in (0, 1]"},
        "cost": {**_COST, "description": "paid when this outcome is taken (default 0)"},
    },
    "context": {
        "p": {"type": "number", "minimum": 0, "maximum": 1, "description": "the scene's probability"},
        "changes": {"type": "object", "additionalProperties": {"type": "number"},
                    "description": "parameter path (e.g. nodes.a.autonomous.next[0].p) -> its value in this scene"},
    },
    "annotation": {
        "count": {"type": "integer", "minimum": 0},
        "interval": _INTERVAL,
        "bool": {"type": "boolean"},
        "text": _TEXT,
    },
}

_NOTES = {"n": "observations (vaplan fit)", "p_ci": "credible interval of p", "cost_ci": "interval of the cost",
          "failure_cost_ci": "interval of the failure cost", "observed": "false: a fitting tool kept the value",
          "source": "where the numbers came from", "note": "free text"}


def _object(kind: str, annotations: dict[str, str]) -> dict:
    values = VALUES[kind]
    if set(values) != set(SCHEMA[kind]):
        raise RuntimeError(f"the JSON Schema's {kind} keys {sorted(values)} differ from the validator's "
                           f"{sorted(SCHEMA[kind])}")
    props: dict[str, Any] = {k: values[k] for k in SCHEMA[kind]}
    for key, ann in annotations.items():
        props[key] = {**VALUES["annotation"][ann], "description": _NOTES.get(key, ann)}
    return {"type": "object", "properties": props, "patternProperties": {"^x-": {}},
            "additionalProperties": False}


def _none_of(*keys: str) -> dict:
    return {"not": {"anyOf": [{"required": [k]} for k in keys]}}


def json_schema() -> dict:
    """The JSON Schema of a ``vaplan/1`` task file (``vaplan schema``; module docstring).

    Returns
    -------
    dict
        A draft 2020-12 schema; ``json.dumps`` it to publish it.

    Examples
    --------
    >>> s = json_schema()
    >>> s["required"], sorted(s["$defs"])
    (['name', 'start', 'subtasks', 'nodes'], ['context', 'group', 'mode', 'node', 'outcome'])
    """
    unknown = set(ANNOTATIONS.values()) - set(VALUES["annotation"])
    if unknown:
        raise RuntimeError(f"annotation kinds without a JSON Schema value: {sorted(unknown)}")
    task = _object("task", {"note": "text"})
    node = _object("node", {"note": "text"})
    # the modes a file declares in ``modes:`` are further keys of an assignable node (any identifier
    # here: the validator checks that each is declared)
    keywords = "|".join((*SCHEMA["node"], "note"))
    other = f"^(?!({keywords})$){MODE_NAME.pattern.lstrip('^')}"
    node["patternProperties"][other] = {**_ref("mode"), "description": "a mode the file declares"}
    node["oneOf"] = [
        {"required": ["goal"], **_none_of("fixed", "subtask", AUTONOMOUS, MANUAL)},
        {"required": ["fixed"], **_none_of("goal", "subtask", AUTONOMOUS, MANUAL)},
        {"required": ["subtask"], "minProperties": 2, **_none_of("goal", "fixed")},
    ]
    mode = _object("mode", ANNOTATIONS)
    mode["oneOf"] = [
        {"required": ["next"], **_none_of("groups")},
        {"required": ["groups"], **_none_of("next", "failure_cost", "failure_to")},
    ]
    group = _object("group", ANNOTATIONS)
    group["required"] = ["next"]
    outcome = _object("outcome", ANNOTATIONS)
    outcome["required"] = ["to", "p"]
    context = _object("context", {})
    context["required"] = ["p"]
    return {
        "$schema": SCHEMA_URI,
        "title": f"{FORMAT} task file",
        "description": "A vaplan task graph (README: Task file format). vaplan check validates what a schema "
                       "cannot: ids that name declared nodes and subtasks, probabilities summing to at most 1.",
        **task,
        "required": ["name", "start", "subtasks", "nodes"],
        "$defs": {"node": node, "mode": mode, "group": group, "outcome": outcome, "context": context},
    }
