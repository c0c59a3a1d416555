"""The argument checks of each layer speak the one message format of ``vaplan._checks``: the
argument (or its place), the rule and the value it got."""

from __future__ import annotations

import argparse
import math
import pathlib

import numpy as np
import pytest

from vaplan.errors import InputError, PlanError


def _arm():
    from vaplan.control.plant import simulate_arm
    from vaplan.control.sliding import BinPickingController

    return lambda **kw: simulate_arm(BinPickingController(), start=(0, 0, 0.3, 0), **kw)


def _cases():
    import vaplan
    from vaplan.analysis.diagnostics import diagnostics
    from vaplan.control import sliding
    from vaplan.runtime._faults import FailureHandling
    from vaplan.runtime.journal import SQLiteRecorder
    from vaplan.runtime.policies import Adaptive

    task = vaplan.load_task(pathlib.Path(vaplan.__file__).parent / "examples" / "disinfection.yaml")
    arm = _arm()
    return [
        (lambda: diagnostics(task, spread="wide"), InputError,
         "--spread: spread must be one of "),
        (lambda: FailureHandling(on_fault="stop"), PlanError, "on_fault must be one of 'end'"),
        (lambda: SQLiteRecorder("/nonexistent/j.db", durability="trials"), InputError,
         "durability must be one of 'event', 'trial', got 'trials' (did you mean 'trial'?)"),
        (lambda: Adaptive(on_timeout="accept"), PlanError,
         "on_timeout must be one of 'apply', 'decline', got 'accept'"),
        (lambda: Adaptive(target=1.5), PlanError,
         "target must be 'optimal', 'optimum' or a level number, got 1.5"),
        (lambda: arm(dt=0.0), InputError, "simulate_arm: dt must be a number > 0, got 0.0"),
        (lambda: arm(latency=-1), InputError, "simulate_arm: latency must be a number >= 0, got -1"),
        (lambda: sliding.check_kinetic_energy(2.0, 0.0), InputError, "moving_mass: v_lim must be a number > 0, got 0.0"),
        (lambda: sliding.BinPickingController().command(0.0, math.nan, 0.0, 0.0), InputError,
         "BinPickingController.command: ey must be a number (finite), got nan"),
    ]


@pytest.mark.parametrize("case", range(9))
def test_layer_checks_name_the_argument_the_rule_and_the_value(case):
    fn, error, start = _cases()[case]
    with pytest.raises(error) as err:
        fn()
    assert str(err.value).startswith(start), str(err.value)


def test_vision_and_data_checks():
    pytest.importorskip("cv2")
    from vaplan.vision.grasp import mask_points
    from vaplan.vision.track import SingleTargetTracker

    with pytest.raises(InputError, match=r"^mask: mask must be a non-empty H x W boolean image, got an empty 4 x 5 image$"):
        mask_points(np.zeros((4, 5), bool))
    with pytest.raises(InputError, match=r"^mask: .*, got shape \(4,\)$"):
        mask_points(np.ones(4, bool))
    with pytest.raises(InputError, match=r"^box: box must be \(x, y, w, h\) with w, h > 0, got \(1, 2, 0, 3\)$"):
        SingleTargetTracker(None).init(np.zeros((8, 8, 3), np.uint8), (1, 2, 0, 3))


def test_cli_argument_types():
    from vaplan.cli.runtime import _positive
    from vaplan.cli.study import _levels, _names
    from vaplan.cli.web import _port

    for parse, text, message in ((_port, "70000", "must be a port number in [0, 65535], got '70000'"),
                                 (_positive, "0", "must be a positive integer, got '0'"),
                                 (_levels, "1,x", "must be levels separated by commas (0,2,...), got '1,x'"),
                                 (_levels, ",", "must be at least one level (0,2,...), got ','"),
                                 (_names, " , ", "must be at least one condition (a,b,...), got ' , '")):
        with pytest.raises(argparse.ArgumentTypeError) as err:
            parse(text)
        assert str(err.value) == message
