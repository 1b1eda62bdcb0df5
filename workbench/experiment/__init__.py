"""The experiment: `workbench run` (its verb, its stages planned, run and resumed, locally or as Ray
tasks, for one task or the grid across tasks), its results (tables, plots, the paper's reference
numbers), its Rerun recording, rollout evaluation and the benchmarks.
Imports `record` and the wings below it, never `teleop`.
"""
