"""Exporters: a plan's model for other tools.

- :mod:`~vaplan.export.prism` - PRISM DTMC/MDP for checking in PRISM or Storm (one plan, or every
  plan a choice: :func:`~vaplan.export.prism.to_prism_choice`);
- :mod:`~vaplan.export.behaviortree` - BehaviorTree.CPP v4 XML.

Both follow the outcome group the engine's rule picks (:func:`vaplan.engine.chosen_groups`), as the
executive does.
"""

from vaplan.export.behaviortree import bt_id, to_behaviortree_xml
from vaplan.export.prism import prism_property, to_prism, to_prism_choice

__all__ = ["to_prism", "prism_property", "to_prism_choice", "to_behaviortree_xml", "bt_id"]
