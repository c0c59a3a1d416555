"""Exporters: a plan's model for other tools (PRISM/Storm, BehaviorTree.CPP v4 XML)."""

from vaplan.export.behaviortree import bt_id, to_behaviortree_xml
from vaplan.export.prism import prism_property, to_prism

__all__ = ["to_prism", "prism_property", "to_behaviortree_xml", "bt_id"]
