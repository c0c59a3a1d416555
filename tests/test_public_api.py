"""The curated public API: every name in ``__all__`` exists, and the names the documentation fixes."""

import vaplan


def test_all_names_resolve():
    for name in vaplan.__all__:
        assert getattr(vaplan, name) is not None, name


def test_fixed_api_names():
    for name in ("load_task", "expected_cost", "levels", "optimum", "vap", "OnlinePlanner"):
        assert callable(getattr(vaplan, name))


# The docstring contract: numpydoc on every public function and class of these packages.
import importlib  # noqa: E402
import inspect  # noqa: E402

DOCUMENTED_PACKAGES = (
    "vaplan", "vaplan.model", "vaplan.engine", "vaplan.planners", "vaplan.analysis", "vaplan.data",
    "vaplan.runtime", "vaplan.sim", "vaplan.vision", "vaplan.control", "vaplan.rosfuse", "vaplan.ros",
    "vaplan.export", "vaplan.study", "vaplan.web", "vaplan.parallel", "vaplan.testing", "vaplan.errors",
)


def _public_objects():
    """``{qualified name: object}`` of every function and class in the packages' ``__all__``."""
    out = {}
    for package in DOCUMENTED_PACKAGES:
        mod = importlib.import_module(package)
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name)
            if inspect.isfunction(obj) or inspect.isclass(obj):
                out[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return out


def _docstring_problems():
    """``{qualified name: problem}`` for every public object that breaks the contract."""
    problems = {}
    for qname, obj in _public_objects().items():
        doc = inspect.getdoc(obj) or ""
        if not doc.strip():
            problems[qname] = "no docstring"
        elif inspect.isfunction(obj):
            params = [p for p in inspect.signature(obj).parameters if p not in ("self", "cls")]
            if params and "\nParameters\n----------" not in "\n" + doc:
                problems[qname] = f"no Parameters section (takes {', '.join(params)})"
        if inspect.isclass(obj) and callable(getattr(obj, "to_dict", None)):
            if not (inspect.getdoc(obj.to_dict) or "").strip():
                problems[f"{qname}.to_dict"] = "to_dict has no docstring"
    return problems


def test_public_api_has_numpydoc_docstrings():
    problems = _docstring_problems()
    assert not problems, "\n".join(f"{k}: {v}" for k, v in sorted(problems.items()))

