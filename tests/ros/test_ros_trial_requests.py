"""The executive node's trial requests (``/vaplan/trial``): what a request may hold, checked
against the task, one-line errors naming the key (no ROS needed)."""

from __future__ import annotations

import json

import pytest
from ros_helpers import TASK

from vaplan.errors import InputError
from vaplan.model import load_task
from vaplan.ros.executive_node import REQUEST_KEYS, parse_trial_request

GOOD = {"trial_id": "op1-data-002", "operator": "op1", "condition": "lab", "phase": "data", "trial_index": 2,
        "autonomous": ["ID", "YAW"], "level": None}


@pytest.fixture(scope="module")
def task():
    return load_task(str(TASK))


def test_a_request_keeps_every_key(task):
    assert parse_trial_request(json.dumps(GOOD), task) == GOOD
    short = parse_trial_request('{"trial_id": "t", "autonomous": []}', task)
    assert tuple(short) == REQUEST_KEYS and short["autonomous"] == [] and short["operator"] is None


@pytest.mark.parametrize("change, place, words", [
    ({"autonomous": ["GRASP"]}, "trial.autonomous", "unknown subtask 'GRASP'"),
    ({"autonomous": "ID"}, "trial.autonomous", "must be a list of subtasks"),
    ({"trial_id": ""}, "trial.trial_id", "must be a non-empty text"),
    ({"trial_index": 0}, "trial.trial_index", "must be an integer >= 1"),
    ({"level": True}, "trial.level", "must be an integer >= 0"),
    ({"phase": 3}, "trial.phase", "must be a text"),
    ({"plan": "auto"}, "trial.plan", "unknown key"),
])
def test_a_bad_request_is_one_line_naming_the_key(task, change, place, words):
    with pytest.raises(InputError) as exc:
        parse_trial_request(json.dumps({**GOOD, **change}), task)
    assert exc.value.place == place and words in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("text", ["not json", "[1, 2]", "null"])
def test_a_request_that_is_no_object_is_refused(task, text):
    with pytest.raises(InputError, match="must be a JSON object"):
        parse_trial_request(text, task)
