"""Rerun observer of closed-loop rollouts: arm geometry, poses, traces, torques, zᵀPz and scores.

Implements :class:`arm_imitation.sim.observer.RolloutObserver`. The rollout engine never imports rerun;
it calls ``on_start(info)``, ``on_step(step)`` T times and ``on_end(scores)`` per lock-step batch
(several batches, e.g. one per policy, may share one observer) and finally ``close()`` (or uses the
observer as a context manager), which finalises the .rrd and renames it into place atomically.

Logging is cheap: ``on_step`` only copies the batch arrays; every ``chunk_steps`` steps, every
``flush_every_s`` wall seconds while a viewer is attached, and at ``on_end``, each rollout's buffered
steps go out as one ``send_columns`` call per entity (Arrow columns built directly from numpy, see
:mod:`arm_imitation.viz.columns`) on the ``step`` (sequence) and ``sim_time`` (duration) timelines.
Bodies welded to the world get one static transform; static geometry is converted once per batch.
The blueprint goes out once, at ``close``, with every rollout logged (one blueprint per recording;
a viewer watching live shows Rerun's own layout until then). Entity layout and blueprint:
:mod:`arm_imitation.viz.layout`.
"""

from __future__ import annotations

import time
import uuid
import warnings
import weakref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr

from arm_imitation.errors import ConfigError
from arm_imitation.sim.observer import RolloutBatchInfo, RolloutStep
from arm_imitation.viz.checks import check_info, check_step, unique_paths
from arm_imitation.viz.columns import colors_column, scalars_column, strips_column, time_indexes, transform_columns
from arm_imitation.viz.geometry import BodyGeometry, geometry_from_xml, static_archetypes, wxyz_to_xyzw
from arm_imitation.viz.layout import build_blueprint, rollout_root, safe_part, scores_path
from arm_imitation.viz.scores import any_values, scores_markdown
from arm_imitation.viz.sinks import RerunConfig, ViewerUnavailableWarning, attach_sinks, finalize_recording, temp_rrd

__all__ = ["RerunConfig", "RerunObserver", "ViewerUnavailableWarning", "scores_markdown"]

_TRACE_RGB = np.array([[220, 40, 40], [30, 160, 80], [140, 60, 200], [20, 150, 170], [200, 120, 0]], np.uint8)
_STRIP_RGB = rr.LineStrips3D.descriptor_colors()


def _color(index: int) -> np.ndarray:
    """(3,) uint8 trace colour of the index-th rollout of a batch (cycles through 5)."""
    return _TRACE_RGB[index % len(_TRACE_RGB)]


@dataclass
class _Batch:
    """State of the batch between on_start and on_end."""

    info: RolloutBatchInfo
    roots: list[str]
    bodies: list[str]
    nbody: int
    moving: list[int]
    buffer: list[tuple] = field(default_factory=list)
    seen: int = 0
    ee_history: list[np.ndarray] = field(default_factory=list)
    prev_ee: np.ndarray | None = None
    last_time: tuple[int, float] | None = None


class RerunObserver:
    """Logs rollouts to Rerun (file always, viewer optionally); see the module docstring.

    Attributes:
        config: the :class:`RerunConfig`.  viewer_url: URL a viewer can use (serve) / was sent to
        (connect), or None when only the file is written.  path: final .rrd path.
    """

    def __init__(self, config: RerunConfig | None = None) -> None:
        self.config = config if config is not None else RerunConfig()
        self.path = Path(self.config.path)
        rec_id = self.config.recording_id or uuid.uuid4().hex
        self._rec = rr.RecordingStream(self.config.application_id, recording_id=rec_id)
        self._tmp = temp_rrd(self.path)
        try:
            self.viewer_url = attach_sinks(self._rec, self.config, self._tmp)
        except BaseException:
            self._tmp.unlink(missing_ok=True)
            raise
        self._finalizer = weakref.finalize(
            self, finalize_recording, self._rec, self._tmp, self.path, self.config.flush_timeout
        )
        self._geometry: dict[str, BodyGeometry] = {}
        self._roots: list[str] = []
        self._labels: list[str] = []
        self._scores: dict[str, list[tuple[str, dict]]] = {}
        self._batch: _Batch | None = None
        self._batch_static: tuple[RolloutBatchInfo, list] | None = None
        self._last_send = time.monotonic()

    @property
    def recording(self) -> rr.RecordingStream:
        """The dedicated recording stream (e.g. to log extra entities)."""
        return self._rec

    @property
    def closed(self) -> bool:
        """True once the .rrd is finalised (close(), garbage collection or interpreter exit)."""
        return not self._finalizer.alive

    def __enter__(self) -> RerunObserver:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---------------------------------------------------------------- protocol
    def on_start(self, info: RolloutBatchInfo) -> None:
        """Validate ``info``, log static geometry, demo, goal and the view's up axis."""
        self._require_open()
        geometry, roots = self._validate_info(info)
        if self._batch is not None:
            warnings.warn(
                "on_start before on_end of the previous batch; flushing it without scores", RuntimeWarning, stacklevel=2
            )
            self._finish_batch()
        bodies = [safe_part(n) for n in geometry.body_names]
        moving = [j for j in range(1, len(bodies)) if j not in geometry.welded]  # body 0 = world
        self._batch = _Batch(info=info, roots=roots, bodies=bodies, nbody=len(bodies), moving=moving)
        for root in roots:
            self._log_static(root, info, geometry, bodies)
        if not self._roots:  # first batch: orient the 3D view's camera (up = against gravity)
            up = rr.ViewCoordinates.RIGHT_HAND_Y_UP if geometry.up == "y" else rr.ViewCoordinates.RIGHT_HAND_Z_UP
            self._rec.log("/", up, static=True)
        self._roots += roots
        if info.policy_label not in self._labels:
            self._labels.append(info.policy_label)

    def on_step(self, step: RolloutStep) -> None:
        """Buffer one control step of all B rollouts (arrays copied; every ``log_every``-th step only);
        send every ``chunk_steps`` buffered steps, or ``flush_every_s`` while a viewer watches."""
        batch = self._require_batch()
        check_step(step, len(batch.roots), batch.nbody)
        batch.seen += 1
        if (batch.seen - 1) % self.config.log_every:
            return
        batch.buffer.append(
            (
                int(step.step),
                float(step.t),
                *(
                    np.array(getattr(step, k), dtype=np.float64)
                    for k in ("q", "qd", "tau", "ee", "xpos", "xquat", "lyapunov")
                ),
            )
        )
        live = self.viewer_url is not None and time.monotonic() - self._last_send >= self.config.flush_every_s
        if len(batch.buffer) >= self.config.chunk_steps or live:
            self._send_buffer()

    def on_end(self, scores: list[dict]) -> None:
        """Send the remaining steps, the full end-effector paths and the scores of this batch."""
        batch = self._require_batch()
        if scores and len(scores) != len(batch.roots):
            warnings.warn(
                f"on_end got {len(scores)} score dicts for {len(batch.roots)} rollouts; logging them by index",
                RuntimeWarning,
                stacklevel=2,
            )
        self._finish_batch(list(scores or []))

    def hold_open(self, seconds: float | None = None) -> None:
        """Serve mode: keep the gRPC proxy up (a viewer connecting late still gets the whole recording)
        until Ctrl-C or ``seconds`` elapse; returns at once in the other modes or without a proxy."""
        if self.config.mode != "serve" or self.viewer_url is None or self.closed:
            return
        self._rec.flush(timeout_sec=self.config.flush_timeout)
        deadline = None if seconds is None else time.monotonic() + seconds
        try:
            while deadline is None or time.monotonic() < deadline:
                time.sleep(0.05 if deadline is None else max(0.0, min(0.05, deadline - time.monotonic())))
        except KeyboardInterrupt:
            pass

    def close(self) -> Path:
        """Finish any open batch, send the blueprint (once, with every rollout), drain the sinks, close
        the .rrd and rename it into place. Idempotent."""
        if self._batch is not None and not self.closed:
            warnings.warn("close() before on_end: flushing the open batch without scores", RuntimeWarning, stacklevel=2)
            self._finish_batch()
        if self._roots and not self.closed:
            self._rec.send_blueprint(build_blueprint(self._roots, self._labels))
        self._finalizer()
        return self.path

    # ---------------------------------------------------------------- internals
    def _require_open(self) -> None:
        if self.closed:
            raise ConfigError(f"RerunObserver for {self.path} is closed; create a new one")

    def _require_batch(self) -> _Batch:
        self._require_open()
        if self._batch is None:
            raise ConfigError("RerunObserver: on_step/on_end called before on_start (order: start, step*, end)")
        return self._batch

    def _validate_info(self, info: RolloutBatchInfo) -> tuple[BodyGeometry, list[str]]:
        check_info(info)
        roots = unique_paths([rollout_root(info.policy_label, n) for n in info.names], set(self._roots))
        if info.model_xml not in self._geometry:
            try:
                self._geometry[info.model_xml] = geometry_from_xml(info.model_xml)
            except ValueError as exc:
                raise ConfigError(f"RolloutBatchInfo.model_xml does not compile in MuJoCo: {exc}") from exc
        return self._geometry[info.model_xml], roots

    def _log_static(self, root: str, info: RolloutBatchInfo, geometry: BodyGeometry, bodies: list[str]) -> None:
        """Static geometry, welded-body poses, demo and goal of one rollout (converted once per batch)."""
        for sub, arch in self._shared_static(info, geometry, bodies):
            self._rec.log(f"{root}/{sub}", arch, static=True)

    def _shared_static(self, info: RolloutBatchInfo, geometry: BodyGeometry, bodies: list[str]) -> list:
        """(sub-path, archetype) logged identically under every rollout of the batch (converted once)."""
        if self._batch_static is not None and self._batch_static[0] is info:
            return self._batch_static[1]
        shared = [(f"arm/{sub}", arch) for sub, arch in static_archetypes(geometry, bodies)]
        shared += [
            (f"arm/{bodies[j]}", rr.Transform3D(translation=pos, quaternion=wxyz_to_xyzw(quat)))
            for j, (pos, quat) in geometry.welded.items()
        ]
        demo = np.asarray(info.demo_ee, dtype=np.float64)
        if demo.size:
            shared.append(
                (
                    "demo",
                    rr.LineStrips3D(
                        [np.c_[demo, np.zeros(len(demo))]], colors=[[120, 120, 120]], radii=0.002, labels=["demo"]
                    ),
                )
            )
        goal = np.r_[np.asarray(info.goal_xy, dtype=np.float64), 0.0]
        shared.append(("goal", rr.Points3D([goal], radii=0.008, colors=[[20, 180, 60]], labels=["goal"])))
        self._batch_static = (info, shared)
        return shared

    def _send_buffer(self) -> None:
        batch = self._batch
        if batch is None or not batch.buffer:
            return
        cols = list(zip(*batch.buffer))
        steps, times = np.array(cols[0], dtype=np.int64), np.array(cols[1], dtype=np.float64)
        q, qd, tau, ee, xpos, xquat, lyap = (np.stack(c) for c in cols[2:])
        prev = ee[:1] if batch.prev_ee is None else batch.prev_ee[None]
        ee3 = np.concatenate([np.concatenate([prev, ee]), np.zeros((len(ee) + 1, ee.shape[1], 1))], axis=2)
        data = {
            "q": q,
            "qd": qd,
            "tau": tau,
            "xpos": xpos,
            "quat": wxyz_to_xyzw(xquat),
            "segments": np.stack([ee3[:-1], ee3[1:]], axis=2),
        }  # segments (K, B, 2, 3): ee_{k-1} -> ee_k
        alive = np.isfinite(q).all(axis=2) & np.isfinite(ee3[1:]).all(axis=2) & np.isfinite(xpos).all(axis=(2, 3))
        full_idx = time_indexes(steps, times)
        for b, root in enumerate(batch.roots):
            ok = alive[:, b] & np.isfinite(data["segments"][:, b]).all(axis=(1, 2))  # NaN rows: dead rollout
            if ok.any():
                idx = full_idx if ok.all() else time_indexes(steps[ok], times[ok])
                self._send_rollout(root, idx, {k: v[ok, b] for k, v in data.items()}, _color(b))
            self._send_lyapunov(root, steps, times, lyap[:, b])
        batch.ee_history.append(ee)
        batch.prev_ee, batch.last_time = ee[-1], (int(steps[-1]), float(times[-1]))
        batch.buffer.clear()
        self._last_send = time.monotonic()

    def _send_rollout(self, root: str, idx: list, d: dict, color: np.ndarray) -> None:
        """One ``send_columns`` per entity of one rollout: K rows (poses, trace, torque + limits, joints)."""
        batch, send = self._batch, self._rec.send_columns
        for j in batch.moving:
            send(
                f"{root}/arm/{batch.bodies[j]}",
                indexes=idx,
                columns=transform_columns(d["xpos"][:, j], d["quat"][:, j]),
            )
        k = len(d["tau"])
        trace = [strips_column(d["segments"]), colors_column(_STRIP_RGB, color, k)]
        send(f"{root}/ee_trace", indexes=idx, columns=trace)
        lim = np.abs(np.asarray(batch.info.torque_limits, dtype=np.float64))
        limits = np.broadcast_to([lim[0], -lim[0], lim[1], -lim[1]], (k, 4))
        send(f"{root}/torque", indexes=idx, columns=[scalars_column(np.concatenate([d["tau"], limits], axis=1))])
        for leaf, key in (("joints/q", "q"), ("joints/qd", "qd")):
            send(f"{root}/{leaf}", indexes=idx, columns=[scalars_column(d[key])])

    def _send_lyapunov(self, root: str, steps: np.ndarray, times: np.ndarray, lyap: np.ndarray) -> None:
        """zᵀPz and log10(zᵀPz) where finite (NaN = the policy has no lifted state)."""
        ok = np.isfinite(lyap)
        if ok.any():
            idx = time_indexes(steps[ok], times[ok])
            self._rec.send_columns(f"{root}/lyapunov/value", indexes=idx, columns=[scalars_column(lyap[ok])])
            self._rec.send_columns(
                f"{root}/lyapunov/log10", indexes=idx, columns=[scalars_column(np.log10(np.maximum(lyap[ok], 1e-300)))]
            )

    def _finish_batch(self, scores: list[dict] | None = None) -> None:
        batch = self._batch
        self._send_buffer()
        if batch.ee_history and batch.last_time is not None:  # the whole path, at the last step
            path = np.concatenate(batch.ee_history)  # (T, B, 2)
            idx = time_indexes([batch.last_time[0]], [batch.last_time[1]])
            for b, root in enumerate(batch.roots):
                points = path[np.isfinite(path[:, b]).all(axis=1), b]
                if len(points):
                    strip = np.c_[points, np.zeros(len(points))][None]  # (1, T, 3)
                    self._rec.send_columns(
                        f"{root}/ee_path",
                        indexes=idx,
                        columns=[strips_column(strip), colors_column(_STRIP_RGB, _color(b), 1)],
                    )
        label = batch.info.policy_label
        for b, score in enumerate((scores or [])[: len(batch.roots)]):
            self._rec.log(f"{batch.roots[b]}/scores", any_values(score), static=True)
            self._scores.setdefault(label, []).append((batch.roots[b].split("/", 3)[3], score))  # name (+suffix)
        if self._scores.get(label):
            self._rec.log(
                scores_path(label),
                rr.TextDocument(scores_markdown(label, self._scores[label]), media_type=rr.MediaType.MARKDOWN),
                static=True,
            )
        self._batch = None
        self._rec.flush(timeout_sec=0.0)  # start draining to the sinks, don't wait
