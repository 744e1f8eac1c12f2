"""Benchmark: cost of the Rerun observer vs the MuJoCo simulation it watches.

Usage: .venv/bin/python tools/bench_rerun_log.py [--batch 20] [--steps 200] [--chunk-steps 100]

Simulates B copies of the real arm (PD + gravity compensation, 0.05 s zero-order hold, 25 physics
steps per control step) in a plain Python loop, once without an observer and once with a
RerunObserver saving an .rrd (on_start + on_step per control step + on_end + close, file included).
Prints wall and process-CPU seconds of each (CPU includes Rerun's background encoder/writer threads)
and the wall time spent inside the observer's hooks, also per rollout-step. On a shared machine wall
clock is noisy: runs are interleaved and the median of --repeats is reported.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("RERUN_TELEMETRY_ENABLED", "false")

import mujoco
import numpy as np

from arm_imitation.sim.arm import ArmConfig
from arm_imitation.sim.observer import RolloutBatchInfo, RolloutStep
from arm_imitation.sim.plant import Plant
from arm_imitation.viz.observer import RerunConfig, RerunObserver

GOAL_Q = np.array([0.4, 1.2])


class _Timed:
    """Wraps an observer and accumulates the wall time spent inside its hooks."""

    def __init__(self, observer: RerunObserver) -> None:
        self.observer, self.per_hook = observer, {}

    def __getattr__(self, name):
        hook = getattr(self.observer, name)

        def timed(*args):
            start = time.perf_counter()
            try:
                return hook(*args)
            finally:
                self.per_hook[name] = self.per_hook.get(name, 0.0) + time.perf_counter() - start

        return timed


def run(arm: Plant, n_batch: int, n_steps: int, observer: _Timed | None) -> tuple[float, float]:
    """(wall s, process CPU s incl. Rerun's threads) of one batch of closed-loop rollouts."""
    rng = np.random.default_rng(0)
    datas = [arm.new_data(GOAL_Q + rng.uniform(-0.5, 0.5, 2)) for _ in range(n_batch)]
    limits, period = arm.torque_limits, 0.05
    substeps = int(round(period / arm.model.opt.timestep))
    info = RolloutBatchInfo(
        names=tuple(f"perturbed/{i:03d}" for i in range(n_batch)),
        model_xml=arm.xml,
        control_period=period,
        goal_xy=arm.kin.fk(GOAL_Q),
        demo_ee=np.zeros((0, 2)),
        torque_limits=limits,
        policy_label="pd",
    )
    start, cpu = time.perf_counter(), time.process_time()
    if observer is not None:
        observer.on_start(info)
    for k in range(n_steps):
        tau = np.empty((n_batch, 2))
        for b, d in enumerate(datas):
            tau[b] = np.clip(3.0 * (GOAL_Q - d.qpos) - 0.3 * d.qvel + d.qfrc_bias, -limits, limits)
            d.ctrl[:] = tau[b]
            for _ in range(substeps):
                mujoco.mj_step(arm.model, d)
        if observer is not None:
            q = np.array([d.qpos for d in datas])
            observer.on_step(
                RolloutStep(
                    step=k + 1,
                    t=(k + 1) * period,
                    q=q,
                    qd=np.array([d.qvel for d in datas]),
                    tau=tau,
                    ee=np.array([d.site_xpos[0, :2] for d in datas]),
                    xpos=np.array([d.xpos for d in datas]),
                    xquat=np.array([d.xquat for d in datas]),
                    lyapunov=((q - GOAL_Q) ** 2).sum(1),
                )
            )
    if observer is not None:
        observer.on_end([{"name": n, "final_distance_mm": 0.0} for n in info.names])
        observer.close()
    return time.perf_counter() - start, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=20, help="rollouts in lock-step (B)")
    parser.add_argument("--steps", type=int, default=200, help="control steps (200 = 10 s at 0.05 s)")
    parser.add_argument("--chunk-steps", type=int, default=RerunConfig.chunk_steps, help="RerunConfig.chunk_steps")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    arm = Plant.build(ArmConfig())
    plain, logged, hooks, sizes = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):  # interleaved, so load changes hit both alike
            plain.append(run(arm, args.batch, args.steps, None))
            path = Path(tmp) / f"bench_{i}.rrd"
            timed = _Timed(RerunObserver(RerunConfig(path=path, chunk_steps=args.chunk_steps)))
            logged.append(run(arm, args.batch, args.steps, timed))
            hooks.append(timed.per_hook)
            sizes.append(path.stat().st_size)
    med = statistics.median
    (p_wall, p_cpu), (w_wall, w_cpu) = [(med(r[0] for r in rs), med(r[1] for r in rs)) for rs in (plain, logged)]
    rollout_steps = args.steps * args.batch
    print(
        f"B={args.batch} rollouts x T={args.steps} control steps (25 physics steps each), "
        f"chunk_steps={args.chunk_steps}, median of {args.repeats}, .rrd {med(sizes) / 1e6:.2f} MB"
    )
    print(f"  simulation only      : wall {p_wall:.3f} s, process CPU {p_cpu:.3f} s")
    print(f"  simulation + observer: wall {w_wall:.3f} s, process CPU {w_cpu:.3f} s")
    in_hooks = med(sum(h.values()) for h in hooks)
    split = ", ".join(f"{k} {med(h[k] for h in hooks):.3f}" for k in hooks[0])
    print(
        f"  wall time inside observer hooks: {in_hooks:.3f} s ({split}) = {100 * in_hooks / p_wall:.1f} % "
        f"of the simulation wall time, {1e6 * in_hooks / rollout_steps:.1f} us per rollout-step"
    )
    print(
        f"  extra process CPU (hooks + Rerun encoder/writer threads): {w_cpu - p_cpu:.3f} s = "
        f"{100 * (w_cpu - p_cpu) / p_cpu:.1f} %, {1e6 * (w_cpu - p_cpu) / rollout_steps:.1f} us per rollout-step"
    )


if __name__ == "__main__":
    main()
