"""The Haar cascade (the thesis' P1 method): integral images against plain sums, the stumps'
training against a brute-force search, a cascade that finds a bright bar on a noisy door, and its
JSON form."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vaplan.errors import InputError
from vaplan.sim.disinfection.door_haar import (
    WINDOW,
    Cascade,
    _best_stumps,
    _rect_sums,
    haar_features,
    integral,
    train_cascade,
)


@settings(max_examples=60, deadline=None)
@given(img=arrays(np.float64, st.tuples(st.integers(1, 12), st.integers(1, 12)), elements=st.floats(-100, 100)),
       data=st.data())
def test_integral_image_rectangle_sums_are_plain_sums(img, data):
    h, w = img.shape
    r = data.draw(st.integers(0, h - 1))
    c = data.draw(st.integers(0, w - 1))
    hh = data.draw(st.integers(1, h - r))
    ww = data.draw(st.integers(1, w - c))
    ii = integral(img)
    got = _rect_sums(ii, np.array([0]), np.array([0]), (r, c, hh, ww))[0]
    assert got == pytest.approx(img[r:r + hh, c:c + ww].sum(), abs=1e-6)
    stack = integral(img[None])
    assert _rect_sums(stack, None, None, (r, c, hh, ww))[0] == pytest.approx(got, abs=1e-6)


def test_features_stay_inside_the_window_and_balance():
    feats = haar_features(WINDOW)
    assert len(feats) > 1000
    for f in feats[::97]:
        used = f[f[:, 4] != 0]
        assert np.all(used[:, 0] + used[:, 2] <= WINDOW) and np.all(used[:, 1] + used[:, 3] <= WINDOW)
        # on a constant window every feature is zero (weights times areas cancel)
        assert sum(rc[4] * rc[2] * rc[3] for rc in used) == 0


@settings(max_examples=40, deadline=None)
@given(values=arrays(np.float64, st.tuples(st.integers(4, 30), st.integers(1, 3)), elements=st.floats(-5, 5)),
       data=st.data())
def test_stump_search_finds_the_least_weighted_error(values, data):
    n = len(values)
    y = np.array(data.draw(st.lists(st.integers(0, 1), min_size=n, max_size=n)))
    w = np.array(data.draw(st.lists(st.floats(0.01, 1.0), min_size=n, max_size=n)))
    err, thr, pol = _best_stumps(values, y, w)
    for j in range(values.shape[1]):
        v = values[:, j]
        best = min(min(w[(p * v < p * t) != y].sum() for p in (1, -1))
                   for t in np.concatenate([v, [v.max() + 1]]))
        assert err[j] == pytest.approx(best, abs=1e-9)
        assert w[((pol[j] * v < pol[j] * thr[j]).astype(int)) != y].sum() == pytest.approx(err[j], abs=1e-9)


def _door(rng, h=60, w=80):
    return 120 + rng.normal(0, 6, (h, w))


def _bar_window(rng):
    win = _door(rng, WINDOW, WINDOW)
    r = int(rng.integers(7, 11))
    win[r:r + 3, 3:17] = 220 + rng.normal(0, 5, (3, 14))
    return win


def test_cascade_finds_a_bright_bar_on_a_noisy_door_and_round_trips():
    rng = np.random.default_rng(1)
    pos = np.array([_bar_window(rng) for _ in range(80)])
    neg = np.array([_door(rng, WINDOW, WINDOW) + (rng.random() < 0.3) * rng.normal(0, 30, (WINDOW, WINDOW))
                    for _ in range(400)])
    casc = train_cascade(pos, neg, stages=3, max_stumps=8, features=800, seed=0)
    assert casc.stages
    img = _door(rng)
    img[30:33, 40:54] = 220
    boxes = casc.detect(img, stride=1, max_size=30)
    assert boxes, "no detection"
    c0, r0, c1, r1 = boxes[0][1]
    assert c0 <= 47 <= c1 and r0 <= 31 <= r1  # the strongest box holds the bar's centre
    assert not casc.detect(_door(np.random.default_rng(5)), stride=2, max_size=30)[:1] or \
        casc.detect(_door(np.random.default_rng(5)), stride=2, max_size=30)[0][0] < boxes[0][0]
    again = Cascade.from_json(casc.to_json())
    ok1, m1 = casc.score_windows(pos[:20])
    ok2, m2 = again.score_windows(pos[:20])
    assert np.array_equal(ok1, ok2) and np.allclose(m1, m2)
    with pytest.raises(InputError, match="not a Haar cascade"):
        Cascade.from_json("{}")


def test_the_robot_runs_the_packaged_cascade_as_its_p1():
    """``DoorModules(p1="haar")``: the autonomous P1 is the trained cascade of the package on the
    colour image; an unknown detector is one line."""
    pytest.importorskip("mujoco")
    from dataclasses import replace

    from vaplan.sim.disinfection.door_autonomous import auto_target_haar
    from vaplan.sim.disinfection.door_haar import load_cascade
    from vaplan.sim.disinfection.door_modules import DoorModules
    from vaplan.sim.disinfection.door_state import TrialState
    from vaplan.sim.disinfection.door_world import DOOR_X, DoorCell, generate_door_scene

    casc = load_cascade()
    assert casc.stages
    sc = replace(generate_door_scene("bar", seed=2).clean(), start=(DOOR_X - 1.2, 0.0, 0.0), handle_y=0.0)
    cell = DoorCell(sc, seed=2)
    st_ = TrialState("t", cell)
    try:
        verdict, _ = auto_target_haar(st_, np.random.default_rng(0), casc)
        assert verdict in ("ok", "target not found")
        assert (st_.target is not None) == (verdict == "ok")
        if st_.target is not None:
            assert np.all(np.isfinite(st_.target)) and abs(st_.target[0] - DOOR_X) < 0.5
    finally:
        cell.close()
    assert DoorModules(p1="haar").p1 == "haar"
    with pytest.raises(InputError, match="unknown P1 detector"):
        DoorModules(p1="cnn")
    with pytest.raises(InputError, match="cannot read the Haar cascade"):
        load_cascade("/nonexistent/cascade.json")
