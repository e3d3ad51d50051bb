"""Hierarchical planning: the global (submap/region graph) planner and the local (motion
primitive, chance-constrained) planner. Operators: ``operators.planner.operator:GlobalPlanner``
and ``operators.planner.operator:LocalPlanner``."""
