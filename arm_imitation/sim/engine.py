"""Lock-step batched closed-loop rollouts of a policy on the MuJoCo arm (headless).

B independent simulations of one arm advance together on MuJoCo's thread pool
(:class:`mujoco.batch.Batch`, bit-identical to one ``MjData`` per simulation at any thread count).
At each control step k the policy is evaluated ONCE for all live rollouts, its torque is clipped to
the actuator limits and held (zero-order hold) for ``substeps`` physics steps — the same control
period and physics timestep as the demonstrations, read from the demo's own MJCF and metadata.

Sample k of a rollout is the state at t = k·T *before* torque k is applied (so sample 0 is the
start state, as in the demos); ``n_steps`` samples take ``n_steps − 1`` control periods.

A rollout for which MuJoCo raises a warning (``d.warning`` counters: NaN/huge state, which MuJoCo
answers by silently resetting the data) or an error, whose state becomes non-finite, or whose policy
torque is non-finite is flagged ``failed`` at that sample and stops; its remaining samples are NaN.
Nothing raises for one bad rollout.

This module never imports rerun: observers (arm_imitation.sim.observer) receive every step.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import batch as mjbatch
from threadpoolctl import threadpool_limits

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.sim.observer import RolloutBatchInfo, RolloutObserver, RolloutStep
from arm_imitation.sim.plant import Plant, TorquePolicy


@dataclass(frozen=True)
class Push:
    """A constant world-frame force ``force`` (3,) N on body ``body`` (at its centre of mass, via
    ``xfrc_applied``) during control periods ``start_step`` .. ``start_step + n_steps − 1``."""

    body: str
    start_step: int
    n_steps: int
    force: tuple[float, float, float]


@dataclass(frozen=True)
class RolloutBatch:
    """B rollouts of one policy on one arm, run in lock-step.

    names (B,): unique, e.g. "perturbed/demo2_007"; scenario (B,); q0, qd0 (B, 2) rad, rad/s;
    n_steps: samples per rollout; pushes (B,) Push or None; model_index (B,) into ``models``
    (index 0 = the plant's own model; others e.g. mass/damping variants with the same layout);
    label: policy label for observers; demo_ee (T, 2) m reference path for observers; meta (B,)
    optional JSON-ready dict per rollout (what the scenario did), carried into the records.
    """

    names: tuple[str, ...]
    scenario: tuple[str, ...]
    q0: np.ndarray
    qd0: np.ndarray
    n_steps: int
    pushes: tuple[Push | None, ...] | None = None
    model_index: np.ndarray | None = None
    models: tuple[mujoco.MjModel, ...] = ()
    label: str = "policy"
    demo_ee: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    meta: tuple[dict, ...] | None = None

    def __post_init__(self) -> None:
        B = len(self.names)
        if np.shape(self.q0) != (B, 2) or np.shape(self.qd0) != (B, 2) or len(self.scenario) != B:
            raise DataShapeError(
                f"RolloutBatch: names, scenario (B,), q0, qd0 (B, 2) must agree; B={B}, "
                f"q0 {np.shape(self.q0)}, qd0 {np.shape(self.qd0)}, scenario {len(self.scenario)}"
            )
        if self.n_steps < 1 or len(set(self.names)) != B:
            raise ConfigError(f"RolloutBatch needs n_steps >= 1 and unique names (n_steps={self.n_steps})")
        for name in ("pushes", "meta"):
            if getattr(self, name) is not None and len(getattr(self, name)) != B:
                raise DataShapeError(f"RolloutBatch.{name} must have one entry per rollout ({B})")
        idx = np.zeros(B, int) if self.model_index is None else np.asarray(self.model_index)
        if idx.shape != (B,) or (B and (idx.min() < 0 or idx.max() > len(self.models))):
            raise ConfigError(f"model_index must be (B,) in 0..{len(self.models)}, got {self.model_index}")


@dataclass(frozen=True)
class EngineConfig:
    """threads: MuJoCo batch threads (0 = all CPUs); blas_threads: BLAS threads while the policy runs
    (small matmuls are slowest multi-threaded on a busy machine); lyapunov: record policy.lyapunov."""

    threads: int = field(default_factory=lambda: len(os.sched_getaffinity(0)))
    blas_threads: int = 1
    lyapunov: bool = True

    def __post_init__(self) -> None:
        if self.threads < 0 or self.blas_threads < 1:
            raise ConfigError(f"threads must be >= 0 and blas_threads >= 1, got {self.threads}, {self.blas_threads}")


@dataclass
class RolloutResult:
    """Outcome of :func:`simulate`, samples every ``dt`` s; NaN after a rollout's failure.

    q, qd, ee, ee_vel (B, T, 2); tau (B, T, 2) applied (clipped) N·m; tau_cmd (B, T, 2) commanded;
    lyapunov (B, T) or None; failed (B,) bool; fail_step (B,) first invalid sample (T if none);
    fail_reason (B,) str; wall_time_s; physics_steps: mj_step substeps actually taken.
    """

    names: tuple[str, ...]
    scenario: tuple[str, ...]
    dt: float
    q: np.ndarray
    qd: np.ndarray
    ee: np.ndarray
    ee_vel: np.ndarray
    tau: np.ndarray
    tau_cmd: np.ndarray
    lyapunov: np.ndarray | None
    failed: np.ndarray
    fail_step: np.ndarray
    fail_reason: list[str]
    wall_time_s: float
    physics_steps: int


class _Pushes:
    """Per-rollout push schedule as arrays, applied through the batch's ``xfrc_applied`` rows."""

    def __init__(self, model: mujoco.MjModel, pushes, B: int) -> None:
        rows = [i for i in range(B) if pushes is not None and pushes[i] is not None]
        self.rows = np.asarray(rows, dtype=int)
        try:
            self.body = np.asarray([model.body(pushes[i].body).id for i in rows], dtype=int)
        except KeyError as exc:
            names = [model.body(j).name for j in range(1, model.nbody)]
            raise ConfigError(f"push on unknown body: {exc}; valid bodies: {names}") from None
        self.start = np.asarray([pushes[i].start_step for i in rows], dtype=int)
        self.stop = self.start + np.asarray([pushes[i].n_steps for i in rows], dtype=int)
        self.force = np.asarray([pushes[i].force for i in rows], dtype=float).reshape(-1, 3)

    def apply(self, xfrc: np.ndarray, k: int) -> None:
        if self.rows.size:
            xfrc[self.rows] = 0.0
            on = (self.start <= k) & (k < self.stop)
            xfrc[self.rows[on], self.body[on], :3] = self.force[on]


def _open_batch(plant: Plant, batch: RolloutBatch, threads: int, bind: tuple[str, ...]) -> mjbatch.Batch:
    """A batch at the start states, forward-computed; ``bind`` output fields (e.g. xpos) made live first."""
    B = len(batch.names)
    sim = mjbatch.Batch(plant.model, B, nthread=threads)
    if batch.models:
        table = (plant.model, *batch.models)
        idx = np.zeros(B, int) if batch.model_index is None else np.asarray(batch.model_index)
        sim.set_models([table[i] for i in idx])
    for name in bind:
        sim.bind(name)
    sim.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
    sim.qpos[:], sim.qvel[:] = batch.q0, batch.qd0
    sim.forward()
    return sim


def _warned(sim, rows: np.ndarray) -> list[tuple[int, list[str]]]:
    """(row, warning names) for rows whose counters are non-zero; then zero them for the next call.

    (After a bad state MuJoCo resets the data and sets the counter to 1, so counts need not rise.)
    """
    hits = []
    for i in rows[sim.warning[rows, :, 1].sum(axis=1) > 0]:
        hits.append((int(i), [mujoco.mjtWarning(w).name for w in range(sim.warning.shape[1]) if sim.warning[i, w, 1]]))
    sim.warning[rows] = 0
    return hits


class _Run:
    """Mutable bookkeeping of one simulate() call."""

    def __init__(self, B: int, T: int, lyap: bool) -> None:
        nan = lambda *s: np.full(s, np.nan)  # noqa: E731
        self.q, self.qd, self.tau, self.tau_cmd = nan(B, T, 2), nan(B, T, 2), nan(B, T, 2), nan(B, T, 2)
        self.lyap = nan(B, T) if lyap else None
        self.alive = np.ones(B, dtype=bool)
        self.fail_step = np.full(B, T, dtype=int)
        self.reason = [""] * B
        self.physics = 0

    def fail(self, rows: np.ndarray, k: int, why: str) -> None:
        for i in np.atleast_1d(rows):
            if self.alive[i]:
                self.alive[i], self.fail_step[i], self.reason[i] = False, k, why
                for arr in (self.q, self.qd, self.tau, self.tau_cmd):
                    arr[i, k:] = np.nan
                if self.lyap is not None:
                    self.lyap[i, k:] = np.nan


def _control(policy, run: _Run, k: int, q: np.ndarray, qd: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Record sample k of the live rows, evaluate the policy once; returns the clipped torque (n, 2)."""
    live = np.flatnonzero(run.alive)
    run.q[live, k], run.qd[live, k] = q, qd
    act_rows = getattr(policy, "act_rows", None)  # a stateful policy is told which rows are live
    cmd = policy.act(q, qd) if act_rows is None else act_rows(live, q, qd)
    cmd = np.asarray(cmd, dtype=np.float64).reshape(len(live), 2)
    run.tau_cmd[live, k] = cmd
    tau = np.clip(cmd, -limits, limits)
    run.tau[live, k] = tau
    if run.lyap is not None and hasattr(policy, "lyapunov"):
        run.lyap[live, k] = policy.lyapunov(q, qd)
    bad = ~np.all(np.isfinite(cmd), axis=1)
    if bad.any():
        run.fail(live[bad], k + 1, f"policy torque non-finite at sample {k}")
    return tau


def _advance(sim, run: _Run, k: int, nstep: int, stage: int) -> None:
    """Step the live rollouts one control period; flag MuJoCo warnings/errors and non-finite states."""
    live = np.flatnonzero(run.alive)
    if not live.size:
        return
    try:
        sim.step(live, nstep=nstep, stage=stage)
    except mjbatch.SimulationError as exc:
        run.fail(exc.ids, k + 1, f"MuJoCo error in control period {k}: {exc}")
    run.physics += nstep * live.size
    for i, hit in _warned(sim, live):
        run.fail(i, k + 1, f"MuJoCo warning {hit} in control period {k}")
    state = np.concatenate([sim.qpos[live], sim.qvel[live]], axis=1)
    run.fail(live[~np.all(np.isfinite(state), axis=1)], k + 1, f"non-finite state after control period {k}")


def _notify(observers, run: _Run, sim, plant: Plant, k: int) -> None:
    q, qd = run.q[:, k], run.qd[:, k]
    ee, _ = plant.ee(q, qd)
    tau = run.tau[:, k - 1] if k > 0 else np.zeros_like(q)
    lyap = run.lyap[:, k] if run.lyap is not None else np.full(len(q), np.nan)
    dead = ~np.isfinite(q[:, 0])
    xpos, xquat = np.array(sim.xpos), np.array(sim.xquat)
    xpos[dead], xquat[dead] = np.nan, np.nan
    step = RolloutStep(
        step=k,
        t=k * plant.control_period,
        q=q.copy(),
        qd=qd.copy(),
        tau=tau.copy(),
        ee=ee,
        xpos=xpos,
        xquat=xquat,
        lyapunov=lyap.copy(),
    )
    for obs in observers:
        obs.on_step(step)


def _start(observers, plant: Plant, batch: RolloutBatch) -> None:
    info = RolloutBatchInfo(
        batch.names,
        plant.xml,
        plant.control_period,
        plant.goal_xy.copy(),
        np.asarray(batch.demo_ee, float),
        plant.torque_limits.copy(),
        batch.label,
        {"scenario": list(batch.scenario)},
    )
    for obs in observers:
        obs.on_start(info)


def _result(run: _Run, batch: RolloutBatch, plant: Plant, wall: float) -> RolloutResult:
    ee, ee_vel = plant.ee(run.q, run.qd)
    return RolloutResult(
        batch.names,
        batch.scenario,
        plant.control_period,
        run.q,
        run.qd,
        ee,
        ee_vel,
        run.tau,
        run.tau_cmd,
        run.lyap,
        ~run.alive,
        run.fail_step,
        run.reason,
        wall,
        run.physics,
    )


def simulate(
    plant: Plant,
    policy: TorquePolicy,
    batch: RolloutBatch,
    config: EngineConfig = EngineConfig(),
    observers: Sequence[RolloutObserver] = (),
    scorer: Callable[[RolloutResult], list[dict]] | None = None,
) -> RolloutResult:
    """Run ``batch`` in lock-step closed loop; observers get start, every sample, and end(scores).

    ``scorer(result)`` (optional) makes the per-rollout score dicts passed to ``on_end``.
    """
    B, T, t0 = len(batch.names), batch.n_steps, time.perf_counter()
    sim = _open_batch(plant, batch, config.threads, ("xpos", "xquat") if observers else ())
    run = _Run(B, T, config.lyapunov)
    for i, hit in _warned(sim, np.arange(B)):
        run.fail(i, 0, f"MuJoCo rejected the start state: {hit}")
    pushes, xfrc, ctrl = _Pushes(plant.model, batch.pushes, B), sim.bind("xfrc_applied"), sim.bind("ctrl")
    stage = mujoco.mjtStage.mjSTAGE_POS if observers else mujoco.mjtStage.mjSTAGE_NONE
    if observers:
        _start(observers, plant, batch)
    with threadpool_limits(limits=config.blas_threads, user_api="blas"):
        for k in range(T):
            live = np.flatnonzero(run.alive)
            if live.size:
                tau = _control(policy, run, k, sim.qpos[live].copy(), sim.qvel[live].copy(), plant.torque_limits)
                ctrl[live] = np.where(np.isfinite(tau), tau, 0.0)
            if observers:
                _notify(observers, run, sim, plant, k)
            if k < T - 1:
                pushes.apply(xfrc, k)
                _advance(sim, run, k, plant.substeps, stage)
    result = _result(run, batch, plant, time.perf_counter() - t0)
    if observers:
        scores = scorer(result) if scorer is not None else []
        for obs in observers:
            obs.on_end(scores)
    return result
