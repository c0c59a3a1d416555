"""What every experiment's ``summary.json`` must say about its two counting rules."""

from __future__ import annotations

MODULE_KEYS = ("autonomous_success", "manual_success", "autonomous_time", "manual_time", "module_n")


def check_thesis_counting(s: dict) -> None:
    """``s["thesis_counting"]`` has the module table's keys over the same modules as the local one,
    and per measured module the thesis' counting has at least as many executions (a re-try is one)
    and no higher success probability (it only adds failures)."""
    tc = s["thesis_counting"]
    assert tc["attribution"] == "thesis"
    assert set(tc) >= set(MODULE_KEYS) | {"optimal_level", "optimum", "ladder"}
    assert set(tc["module_n"]) == set(s["module_n"])
    for key, n_local in s["module_n"].items():
        sub, mode = key.split("/")
        if n_local == 0:
            continue
        assert tc["module_n"][key] >= n_local, key
        assert tc[f"{mode}_success"][sub] <= s[f"{mode}_success"][sub] + 1e-5, key
    if tc["ladder"] is None:  # every pass charged: no plan has a finite expected cost
        assert tc["optimal_level"] is None and tc["optimum"] is None and tc["plan_error"]
        return
    assert [r["level"] for r in tc["ladder"]] == list(range(len(tc["ladder"])))
    assert 0 <= tc["optimal_level"] < len(tc["ladder"])
