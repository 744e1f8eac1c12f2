"""Koopman model parameterizations and models (pure torch + numpy/scipy; no mujoco, mcap or rerun).

Modules: stable (Prop. 1 A(L, R)), stabilizable (Prop. 3 triple with K = (BᵀB)⁻¹(BᵀA_CL − S)),
converse (Lyapunov converse, least squares, LQR), embedding (φ, φ_L, [I 0]), alpha (pre-feedback
maps), rollout (exact A^t rollouts, batch checks), nets (batched MLPs, seeded init), base/m1/m2 (the
batched models), models (registry, ``make_model``), certificate (JSON stability certificates).
Everything is float64 and batched over a leading model dimension E.
"""
