"""The curated public API: every name in ``__all__`` exists, and the names the documentation fixes."""

import vaplan


def test_all_names_resolve():
    for name in vaplan.__all__:
        assert getattr(vaplan, name) is not None, name


def test_fixed_api_names():
    for name in ("load_task", "expected_cost", "levels", "optimum", "vap", "OnlinePlanner"):
        assert callable(getattr(vaplan, name))
