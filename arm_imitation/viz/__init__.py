"""Rerun recordings of rollouts, as an observer of the engine: the observer (observer), sinks
(sinks), blueprint and paths (layout), arm geometry (geometry), columns (columns), input checks
(checks) and score panels (scores)."""
