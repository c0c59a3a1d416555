"""Storm as the trusted reference: check a plan's PRISM export (exact enough for cyclic chains)."""

from __future__ import annotations

from support import require_module


def storm_value(task, autonomous, prop: str, tmp_path, *, groups: str = "all") -> float:
    """``prop`` checked by Storm on the plan's model (:func:`vaplan.export.to_prism` with
    ``groups``), from the initial state. Storm's native solver at precision 1e-12 and policy iteration for minima: its
    default precision (1e-6) is too coarse for the loops of the bundled examples."""
    stormpy = require_module("stormpy")
    from stormpy.environments import Environment, MinMaxMethod

    from vaplan.export import to_prism

    f = tmp_path / "m.prism"
    f.write_text(to_prism(task, autonomous, groups=groups))
    prog = stormpy.parse_prism_program(str(f))
    props = stormpy.parse_properties(prop, prog)
    model = stormpy.build_model(prog, props)
    env = Environment()
    env.solver().native().precision = stormpy.Rational(1e-12) if hasattr(stormpy, "Rational") else 1e-12
    env.solver().min_max().method = MinMaxMethod.POLICY_ITERATION
    res = stormpy.model_checking(model, props[0], environment=env)
    return float(res.get_value(model.initial_states[0]))
