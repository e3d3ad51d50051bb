"""Test worlds and synthetic data for tests, benchmarks and demos — never used by an operator.

- :mod:`.floorplans`: 2-D floor plans of walls and boxes, the Gaussians a mapper would put on them,
  their ground-truth occupancy (planner tests, ``tools/bench_collision.py``).
- :mod:`.planner_loop`: a kinematic 2-D closed loop that runs both planner operators in the
  in-process harness on a floor plan (planner closed-loop tests).
- :mod:`.submaps`: synthetic submaps with known objects and features (clusterer tests,
  ``tools/bench_clusterer.py``).
"""
