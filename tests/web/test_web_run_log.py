"""The console's run log reads as text: no Python reprs of the executive's log payloads."""

from __future__ import annotations

from vaplan.web.run_thread import ConsoleRecorder


class _Console:
    def __init__(self):
        self.lines: list[tuple[str, str]] = []

    def _log(self, kind, text, **data):
        self.lines.append((kind, text))

    def _trial_begun(self, trial_id):
        pass


def test_log_payloads_and_trials_are_text_not_reprs():
    c = _Console()
    tap = ConsoleRecorder(None, c._log, c._trial_begun)
    tap.begin_trial({"trial_id": "t1", "policy": "plan", "level": None})
    tap.log("t1", "failure-transition", {"node": "take", "to": "S", "count": 2, "reason": None}, wall=0.0, mono=0.0)
    tap.log("t1", "note", ["a", "b"], wall=0.0, mono=0.0)
    assert c.lines == [("trial", "trial t1 started (policy plan)"),
                       ("failure-transition", "failure-transition: node take, to S, count 2, reason -"),
                       ("note", "note: a, b")]
    assert not any(ch in text for _, text in c.lines for ch in "{}[]'")


def test_console_command_checks_name_the_field_the_rule_and_the_value():
    import pathlib

    import pytest

    import vaplan
    from vaplan.errors import InputError
    from vaplan.web import Hub, RunController

    task = vaplan.load_task(pathlib.Path(vaplan.__file__).parent / "examples" / "pick_with_resets.yaml")
    run = RunController(Hub(), modules_factory=lambda t: None)
    with pytest.raises(InputError) as err:
        run.answer_proposal("p1", "yes")
    assert str(err.value) == "approve: approve must be true or false, got 'yes'"
    with pytest.raises(InputError) as err:
        run.start(task, task_id="t", policy="vapp", unattended=True)
    assert str(err.value) == "policy: policy must be one of 'vap', 'adaptive', got 'vapp' (did you mean 'vap'?)"
    with pytest.raises(InputError) as err:
        run.start(task, task_id="t", policy="adaptive", on_timeout="accept", unattended=True)
    assert str(err.value).startswith("on_timeout: on_timeout must be one of 'apply', 'decline', got 'accept'")
    assert not run.active
