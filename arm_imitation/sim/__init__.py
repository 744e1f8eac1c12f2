"""Simulation in MuJoCo: the arm's MJCF (arm), the plant every stage shares (plant), the
computed-torque expert (expert), the batched closed-loop engine (engine) and its observer protocol
(observer), a reference PD policy (pd)."""
