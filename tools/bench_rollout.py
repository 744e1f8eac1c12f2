"""Benchmark: physics steps/s of closed-loop rollouts with the policy in the loop vs MuJoCo's own
multi-threaded open-loop ``mujoco.rollout`` on the same arm (the practical ceiling).

Both run the arm of a real recorded demonstration for the same number of physics steps on the same
number of threads. The closed loop is rollout.simulate: B lock-step rollouts from perturbed starts,
the trained policy evaluated once per control step for the whole batch (plus z^T P z for M2), ZOH
torques over ``substeps`` physics steps. The ceiling replays the closed loop's own applied torques
open loop with ``mujoco.rollout.rollout`` in one call, so both do exactly the same physics (the
final states agree bitwise); zero-torque open loop (the arm falls onto its joint limits) is also
shown. Each figure is the best of ``--repeat`` runs.

    .venv/bin/python tools/bench_rollout.py [--run RUN_DIR --demos DIR] [--batch 1024]
        [--steps 80] [--threads 2] [--repeat 3] [--json PATH]

Without --run it records Angle demos 0..2 to a temp folder and trains a small M2 (coupling) policy.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from arm_imitation.atomic import atomic_write_json
from arm_imitation.data.writer import read_demo
from arm_imitation.eval.scenarios import ScenarioConfig, demo_case, perturbed_starts
from arm_imitation.sim.engine import EngineConfig, RolloutBatch, simulate
from arm_imitation.sim.plant import Plant


def make_run(tmp: Path, iters: int) -> tuple[Path, Path]:
    """Record Angle demos 0..2 (with excitation) and train a small M2 policy; (run dir, demo dir)."""
    from arm_imitation.data.augment import AugmentConfig
    from arm_imitation.data.recorder import DemoRecorder
    from arm_imitation.data.settings import RecordConfig
    from arm_imitation.learn.config import TrainSettings
    from arm_imitation.learn.training import train

    rec = DemoRecorder(RecordConfig(augment=AugmentConfig(n_noise=1, n_perturb=1, n_goal=1)))
    for k in range(3):
        rec.record("Angle", k, tmp / "demos")
    run = tmp / "run"
    train(TrainSettings(demo_dir=tmp / "demos" / "Angle", out=run, max_iters=iters, patience=0, progress=False))
    return run, tmp / "demos" / "Angle"


def closed_loop(plant, policy, q0, qd0, steps: int, cfg: EngineConfig):
    """One lock-step closed-loop batch: (wall s, physics steps, RolloutResult)."""
    names = tuple(f"b/{i}" for i in range(len(q0)))
    batch = RolloutBatch(names, ("bench",) * len(q0), q0, qd0, n_steps=steps + 1)
    res = simulate(plant, policy, batch, cfg)
    if res.failed.any():
        raise SystemExit(f"{int(res.failed.sum())} benchmark rollouts failed: {res.fail_reason[res.failed.argmax()]}")
    return res.wall_time_s, res.physics_steps, res


def open_loop(plant, q0, qd0, control: np.ndarray, threads: int):
    """mujoco.rollout from the same starts with per-substep ``control`` (B, nstep, 2), one call:
    (wall s, physics steps, final states (B, 4) [q, qd])."""
    m, spec = plant.model, mujoco.mjtState.mjSTATE_FULLPHYSICS
    d = mujoco.MjData(m)
    state = np.empty((len(q0), mujoco.mj_stateSize(m, spec)))
    for i, (q, qd) in enumerate(zip(q0, qd0)):
        d.qpos[:], d.qvel[:] = q, qd
        mujoco.mj_getState(m, d, state[i], spec)
    datas = [mujoco.MjData(m) for _ in range(threads)]
    control = np.ascontiguousarray(control)
    t0 = time.perf_counter()
    out, _ = mj_rollout.rollout(m, datas, state, control)
    wall = time.perf_counter() - t0
    return wall, control.shape[0] * control.shape[1], out[:, -1, 1 : 1 + 2 * m.nq]


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", type=Path, help="trained run dir (default: train a small one)")
    p.add_argument("--demos", type=Path, help="the run's demo folder (DIR/<Shape>)")
    p.add_argument("--batch", type=int, default=1024, help="rollouts per lock-step batch")
    p.add_argument("--steps", type=int, default=80, help="control periods per rollout")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeat", type=int, default=3, help="interleaved repeats; the best of each is kept")
    p.add_argument("--iters", type=int, default=200, help="training iterations without --run")
    p.add_argument("--json", type=Path, help="also write the figures here")
    return p.parse_args(argv)


def setup(args):
    """(plant, policy, q0, qd0): the run's held-out demo arm and ``--batch`` perturbed starts."""
    from arm_imitation.learn.deploy import load_policy

    with tempfile.TemporaryDirectory() as tmp:
        run, demos = (args.run, args.demos) if args.run else make_run(Path(tmp), args.iters)
        policy = load_policy(run)
        k = policy.config["data"]["holdout"][0]
        rec = read_demo(Path(demos) / f"demo_{k}.mcap")
    plant = Plant.from_demo(rec.mjcf_xml, rec.metadata)
    case = demo_case(k, rec.q, rec.qd, plant)
    q0, qd0 = perturbed_starts(plant, case, ScenarioConfig(n_perturbed=args.batch, seed=1))
    return plant, policy, q0, qd0


def measure(args, plant, policy, q0, qd0) -> dict:
    """Best (wall, steps, extra) per variant over ``--repeat`` interleaved rounds (the machine is shared)."""
    configs = {
        "closed_loop": EngineConfig(args.threads),
        "closed_loop_no_lyapunov": EngineConfig(args.threads, lyapunov=False),
        "closed_loop_1_thread": EngineConfig(1),
    }
    best: dict = {}
    keep = lambda name, r: best.__setitem__(name, min(best.get(name, r), r, key=lambda x: x[0]))  # noqa: E731
    for _ in range(args.repeat):
        for name, cfg in configs.items():
            keep(name, closed_loop(plant, policy, q0, qd0, args.steps, cfg))
        res = best["closed_loop"][2]
        replay = np.repeat(res.tau[:, :-1], plant.substeps, axis=1)  # the closed loop's torques, per substep
        keep("open_loop_replay_ceiling", open_loop(plant, q0, qd0, replay, args.threads))
        keep("open_loop_zero_torque", open_loop(plant, q0, qd0, 0 * replay, args.threads))
    return best


def main(argv=None) -> int:
    args = parse_args(argv)
    plant, policy, q0, qd0 = setup(args)
    runs = measure(args, plant, policy, q0, qd0)
    res = runs["closed_loop"][2]
    final = np.concatenate([res.q[:, -1], res.qd[:, -1]], axis=1)
    mismatch = float(np.max(np.abs(runs["open_loop_replay_ceiling"][2] - final)))
    ceiling = runs["open_loop_replay_ceiling"][1] / runs["open_loop_replay_ceiling"][0]
    rows = {
        name: {
            "wall_s": r[0],
            "physics_steps": r[1],
            "steps_per_s": r[1] / r[0],
            "fraction_of_ceiling": r[1] / r[0] / ceiling,
        }
        for name, r in runs.items()
    }
    print(
        f"arm {plant.variant}, {plant.substeps} substeps per control period, batch {args.batch}, "
        f"{args.steps} control periods, {args.threads} threads, policy {policy.method}; "
        f"ceiling = mujoco.rollout replaying the closed loop's torques open loop "
        f"(final-state difference {mismatch:.1e})"
    )
    for name, r in rows.items():
        print(
            f"{name:26s} {r['steps_per_s']:12,.0f} physics steps/s  ({100 * r['fraction_of_ceiling']:5.1f} % "
            f"of ceiling; {r['physics_steps']:,} steps in {r['wall_s']:.3f} s)"
        )
    rows["replay_final_state_max_abs_diff"] = mismatch
    if args.json:
        atomic_write_json(args.json, {"args": {k: str(v) for k, v in vars(args).items()}, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
