"""Scoring: the metrics (``metrics``: ATE, RPE, relation errors, map IoU, NEES, filter health,
cross-checked against evo in the tests) and the scorers that turn a run's output into record
columns (``scoring``)."""
