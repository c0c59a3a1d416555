"""Features from peripheral streams, for the probability predictors (thesis Fig. 7.1).

:class:`FeatureExtractor` keeps the last ``window`` readings of every numeric member of every
peripheral and maps them to a flat ``dict[str, float]``::

    fx = FeatureExtractor(config.peripherals, window=10)
    features = fx.update(message)          # after each received Message
    features["block_1.range_0.mean"]       # mean of the first range reading over the window

Keys are ``<peripheral>.<member>.<stat>`` with stat in ``last``, ``mean``, ``min``, ``max``,
``std`` (population), ``delta`` (last minus oldest in the window), plus ``<peripheral>.count``
(messages seen). A member is named by :attr:`Declaration.member_names
<vaplan.rosfuse.protocol.Declaration.member_names>`: its ``<UNITS>`` label, suffixed ``_0``, ``_1``,
... when the label repeats (``bool_0``, ``bool_1``, ``range_0`` ...), or ``m<i>`` without units.
String members are not features. Every update returns the features of all peripherals seen so far,
so a predictor always receives the same keys once each peripheral has reported.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable

from vaplan._checks import check_int
from vaplan.rosfuse.protocol import FLOAT, INT, STRING, Declaration, Message

__all__ = ["FeatureExtractor", "STATS"]

STATS = ("last", "mean", "min", "max", "std", "delta")


class FeatureExtractor:
    """Sliding-window statistics of peripheral readings.

    Parameters
    ----------
    declarations : iterable of Declaration
        The peripherals to follow; messages of other names are ignored.
    window : int
        Readings kept per member (>= 1).
    """

    def __init__(self, declarations: Iterable[Declaration], *, window: int = 10):
        self.window = check_int(window, "window", low=1)  # an InputError, so also a ValueError
        self._decls = {d.name: d for d in declarations}
        self._labels = {n: d.member_names for n, d in self._decls.items()}
        self._hist: dict[str, list[deque]] = {}
        self._count: dict[str, int] = {}
        self._features: dict[str, float] = {}

    def update(self, message: Message) -> dict[str, float]:
        """Add one message; return a copy of all current features."""
        decl = self._decls.get(message.name)
        if decl is None or tuple(message.data_types) != decl.data_types:
            return dict(self._features)
        hist = self._hist.setdefault(message.name, [deque(maxlen=self.window) for _ in decl.data_types])
        self._count[message.name] = self._count.get(message.name, 0) + 1
        labels = self._labels[message.name]
        for i, (t, v) in enumerate(zip(decl.data_types, message.values(), strict=True)):
            if t == STRING:
                continue
            assert t in (FLOAT, INT)
            h = hist[i]
            h.append(float(v))
            n = len(h)
            mean = math.fsum(h) / n
            var = math.fsum((x - mean) ** 2 for x in h) / n
            key = f"{message.name}.{labels[i]}"
            self._features[f"{key}.last"] = h[-1]
            self._features[f"{key}.mean"] = mean
            self._features[f"{key}.min"] = min(h)
            self._features[f"{key}.max"] = max(h)
            self._features[f"{key}.std"] = math.sqrt(var)
            self._features[f"{key}.delta"] = h[-1] - h[0]
        self._features[f"{message.name}.count"] = float(self._count[message.name])
        return dict(self._features)

    def features(self) -> dict[str, float]:
        """The current features without adding a message."""
        return dict(self._features)
