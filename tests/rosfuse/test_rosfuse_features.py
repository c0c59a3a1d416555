"""The feature extractor from peripheral streams."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vaplan.rosfuse.features import FeatureExtractor
from vaplan.rosfuse.protocol import Declaration, Message

BLOCK = Declaration(
    "block_1",
    (2, 2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 0, 0, 2),
    ("bool", "bool", "range", "range", "range", "adc_raw", "adc_raw", "roll", "pitch", "yaw", "accx",
     "accy", "accz", "temperature"),
)
TAGGED = Declaration("tag", (1, 0))


def test_labels():
    assert BLOCK.member_names[:8] == ("bool_0", "bool_1", "range_0", "range_1", "range_2", "adc_raw_0",
                                      "adc_raw_1", "roll")
    assert TAGGED.member_names == ("m0", "m1")


def test_names_that_would_collide_are_refused():
    with pytest.raises(ValueError, match="members 0 and 2 would both be named 'range_0'"):
        Declaration("b", (2, 2, 2), ("range", "range", "range_0"))


def test_window_statistics():
    fx = FeatureExtractor([BLOCK, TAGGED], window=3)
    for r in (100, 110, 130, 70):
        vals = [1, 0, r, 0, 0, 0, 0, 0.5, 0.0, 0.0, 0.0, 0.0, 9.8, 25]
        f = fx.update(Message.from_values(BLOCK, vals))
    assert f["block_1.range_0.last"] == 70.0
    assert f["block_1.range_0.mean"] == pytest.approx((110 + 130 + 70) / 3)
    assert f["block_1.range_0.min"] == 70.0 and f["block_1.range_0.max"] == 130.0
    assert f["block_1.range_0.delta"] == -40.0
    assert f["block_1.range_0.std"] == pytest.approx(math.sqrt(((110 - 103.333) ** 2 + (130 - 103.333) ** 2 + (70 - 103.333) ** 2) / 3), rel=1e-3)
    assert f["block_1.count"] == 4.0
    g = fx.update(Message.from_values(TAGGED, ["id", 2.0]))
    assert "tag.m0.last" not in g and g["tag.m1.last"] == 2.0 and "block_1.range_0.last" in g
    assert fx.update(Message("other", (2,), int_members=(1,))) == g  # unknown: ignored
    assert all(isinstance(v, float) for v in g.values())


@given(st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=40), st.integers(1, 10))
def test_matches_plain_reference(xs, window):
    d = Declaration("p", (0,))
    fx = FeatureExtractor([d], window=window)
    for x in xs:
        f = fx.update(Message("p", (0,), float_members=(x,)))
    w = xs[-window:]
    mean = sum(w) / len(w)
    assert f["p.m0.mean"] == pytest.approx(mean, abs=1e-6)
    assert f["p.m0.min"] == min(w) and f["p.m0.max"] == max(w) and f["p.m0.delta"] == w[-1] - w[0]
    assert f["p.m0.std"] == pytest.approx(math.sqrt(sum((x - mean) ** 2 for x in w) / len(w)), abs=1e-6)


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_window_is_a_positive_integer(bad):
    with pytest.raises(ValueError, match=rf"^window must be an integer >= 1, got {bad}$"):
        FeatureExtractor([BLOCK], window=bad)
    assert FeatureExtractor([BLOCK], window=4.0).window == 4
