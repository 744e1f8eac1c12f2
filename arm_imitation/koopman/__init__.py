"""Koopman model parameterizations and models (pure torch; no mujoco, mcap or rerun)."""
