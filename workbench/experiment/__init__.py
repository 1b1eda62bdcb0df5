"""The experiment: `workbench run`'s stages (planned, run, resumed), its results (tables, plots,
the paper's reference numbers), its Rerun recording, rollout evaluation and the benchmarks.
Imports `record` and the wings below it, never `teleop`.
"""
