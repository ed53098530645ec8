"""``uavtune tune``: search a pipeline's parameters against the truth of a source, with Optuna.

- :mod:`~uavtune.tune.objective`: a parameter set scored over the source (error against the
  truth by the pipeline family's measure, coverage, time per frame);
- :mod:`~uavtune.tune.space`: the search space, derived from the parameter declarations;
- :mod:`~uavtune.tune.study`: the study (stored, resumable, shared by worker processes), the
  Pareto front, the best trial as a preset, plots.

The objectives are the 95th percentile of the per-frame error (a missed frame counts as the
family's cap) — for a family that finds objects, 100 - F1 of its boxes pooled over the frames —
and the pipeline's milliseconds per frame: a Pareto front shows what accuracy costs.
``--objective error`` searches the error alone, with pruning of hopeless trials on the frames seen
so far (Optuna prunes single-objective studies only).
"""
