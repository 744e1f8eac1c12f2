"""Evaluation on the plant: scenarios (scenarios), per-rollout scores (scoring), paired statistics
(stats), the plant-level linearisation check (plant_check) and whole runs (evaluate)."""
