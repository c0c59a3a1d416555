"""Exporters: a plan's model for other tools (PRISM/Storm; BehaviorTree.CPP lives in vaplan.runtime)."""

from vaplan.export.prism import prism_property, to_prism

__all__ = ["to_prism", "prism_property"]
