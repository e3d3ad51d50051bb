"""Hierarchical planning: the global (submap/region graph) planner and the local (motion
primitive, chance-constrained) planner. Operators: ``operators.planner.global_operator:GlobalPlanner``
and ``operators.planner.local_operator:LocalPlanner``."""
