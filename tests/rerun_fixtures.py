"""Physically consistent rollouts for the Rerun observer tests: the real arm, stepped in MuJoCo.

A PD + gravity-compensation controller (no learned policy) drives B copies of the real two-link arm
from different starts to one goal posture with zero-order-hold torques, clipped to the limits.
"""

from __future__ import annotations

import socket
from collections import defaultdict
from dataclasses import dataclass

import mujoco
import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from arm_imitation.sim.arm import ArmConfig
from arm_imitation.sim.observer import RolloutBatchInfo, RolloutStep
from arm_imitation.sim.plant import Plant

GOAL_Q = np.array([0.4, 1.2])
KP, KD = 10.0, 1.0
P_LYAP = np.diag([KP, KP, 1.0, 1.0])


@dataclass
class SimBatch:
    """A batch description and the T control steps (what the engine would hand to an observer)."""

    info: RolloutBatchInfo
    steps: list[RolloutStep]
    arm: Plant
    geom_world: list[dict]  # per step: {"geom_xpos": (B, ngeom, 3), "geom_xmat": (B, ngeom, 9)}


def simulate_batch(
    n_steps: int = 100,
    starts: np.ndarray | None = None,
    label: str = "pd",
    names: tuple[str, ...] | None = None,
    control_period: float = 0.01,
    nan_lyapunov: tuple[int, ...] = (2,),
) -> SimBatch:
    """Step B arms in MuJoCo under PD + gravity compensation; ``nan_lyapunov`` rollouts report NaN."""
    arm = Plant.build(ArmConfig())
    starts = np.array([[0.0, 0.6], [0.8, 1.8], [-0.3, 0.9]]) if starts is None else starts
    names = names or tuple(f"nominal/demo_{i}" for i in range(len(starts)))
    datas = [arm.new_data(q0) for q0 in starts]
    substeps = int(round(control_period / arm.model.opt.timestep))
    limits = arm.torque_limits
    kin = arm.kin
    info = RolloutBatchInfo(
        names=names,
        model_xml=arm.xml,
        control_period=control_period,
        goal_xy=np.asarray(kin.fk(GOAL_Q), dtype=float).reshape(2),
        demo_ee=np.array([arm.site_xy(datas[0]) * (1 - s) + s * kin.fk(GOAL_Q) for s in np.linspace(0, 1, 30)]),
        torque_limits=limits,
        policy_label=label,
    )
    steps, world = [], []
    for k in range(n_steps):
        tau = np.array([np.clip(KP * (GOAL_Q - d.qpos) - KD * d.qvel + d.qfrc_bias, -limits, limits) for d in datas])
        for d, u in zip(datas, tau):
            d.ctrl[:] = u
            for _ in range(substeps):
                mujoco.mj_step(arm.model, d)
            mujoco.mj_forward(arm.model, d)
        z = np.array([np.r_[d.qpos - GOAL_Q, d.qvel] for d in datas])
        lyap = np.einsum("bi,ij,bj->b", z, P_LYAP, z)
        lyap[list(nan_lyapunov)] = np.nan
        steps.append(
            RolloutStep(
                step=k + 1,
                t=(k + 1) * control_period,
                q=np.array([d.qpos for d in datas]),
                qd=np.array([d.qvel for d in datas]),
                tau=tau,
                ee=np.array([arm.site_xy(d) for d in datas]),
                xpos=np.array([d.xpos for d in datas]),
                xquat=np.array([d.xquat for d in datas]),
                lyapunov=lyap,
            )
        )
        world.append(
            {"geom_xpos": np.array([d.geom_xpos for d in datas]), "geom_xmat": np.array([d.geom_xmat for d in datas])}
        )
    return SimBatch(info=info, steps=steps, arm=arm, geom_world=world)


def drive(observer, batch: SimBatch, scores: list[dict] | None = None) -> None:
    """Feed one batch through the observer protocol: start, step * T, end."""
    observer.on_start(batch.info)
    for step in batch.steps:
        observer.on_step(step)
    observer.on_end(scores if scores is not None else default_scores(batch))


def default_scores(batch: SimBatch) -> list[dict]:
    """Score dicts shaped like the engine's records (final distance from the real simulation)."""
    final = batch.steps[-1].ee
    dist = np.linalg.norm(final - batch.info.goal_xy, axis=1) * 1000.0
    return [
        {"name": n, "final_distance_mm": float(d), "converged": bool(d < 5.0), "nse_task": 0.1 * (i + 1)}
        for i, (n, d) in enumerate(zip(batch.info.names, dist))
    ]


def free_port() -> int:
    """A TCP port nobody listens on (bound and released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def read_rrd(path) -> dict[str, list[pa.RecordBatch]]:
    """Entity path -> Arrow record batches of every chunk of the first recording in an .rrd."""
    entities = defaultdict(list)
    for chunk in RrdReader(path).stream():
        entities[chunk.entity_path].append(chunk.to_record_batch())
    return entities


def temporal(batches, component):
    """(steps (K,), sim_time (K,) s, values (K, ...)) of a temporal component, sorted by step."""
    rows = []
    for rb in batches:
        if "step" in rb.schema.names and component in rb.schema.names:
            ns = rb.column("sim_time").cast(pa.int64()).to_pylist()
            rows += zip(rb.column("step").to_pylist(), ns, rb.column(component).to_pylist())
    rows.sort(key=lambda r: r[0])
    return (
        np.array([r[0] for r in rows]),
        np.array([r[1] for r in rows]) * 1e-9,
        np.array([r[2] for r in rows], dtype=np.float64),
    )


def static(batches, component):
    """Latest static value of a component (a list: one entry per instance); later logs override."""
    rb = [rb for rb in batches if component in rb.schema.names and "step" not in rb.schema.names][-1]
    return rb.column(component).to_pylist()[0]


def blueprint_queries(reader: RrdReader, store) -> list[str]:
    """Every ViewContents query expression of one blueprint store."""
    return [
        q
        for c in reader.stream(store=store)
        for rb in [c.to_record_batch()]
        if "ViewContents:query" in rb.schema.names
        for q in rb.column("ViewContents:query").to_pylist()[0]
    ]
