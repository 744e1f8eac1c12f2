"""Rerun observer: the real arm stepped in MuJoCo, .rrd written and read back with rerun.chunk.RrdReader.

No viewer is spawned and nothing connects anywhere (see test_rerun_sinks.py for the viewer modes).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader
from rerun_fixtures import blueprint_queries, default_scores, drive, read_rrd, simulate_batch, static, temporal
from scipy.spatial.transform import Rotation

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.viz.layout import TORQUE_SERIES, rollout_root
from arm_imitation.viz.observer import RerunConfig, RerunObserver


@pytest.fixture(scope="module")
def batch():
    return simulate_batch()


@pytest.fixture(scope="module")
def recording(batch, tmp_path_factory):
    """Path and entity -> record batches of one saved recording of ``batch``."""
    path = tmp_path_factory.mktemp("rrd") / "rollouts.rrd"
    with RerunObserver(RerunConfig(path=path, chunk_steps=32, recording_id="test-rec")) as obs:
        drive(obs, batch)
    return path, read_rrd(path)


def test_time_series_values_are_what_was_sent(batch, recording):
    _, ents = recording
    sent = {k: np.array([getattr(s, k) for s in batch.steps]) for k in ("q", "qd", "tau", "lyapunov")}
    t_sent = np.array([s.t for s in batch.steps])
    for b, name in enumerate(batch.info.names):
        root = rollout_root("pd", name)
        for leaf, key in (("torque", "tau"), ("joints/q", "q"), ("joints/qd", "qd")):
            steps, times, values = temporal(ents[f"{root}/{leaf}"], "Scalars:scalars")
            np.testing.assert_array_equal(steps, [s.step for s in batch.steps])
            np.testing.assert_allclose(times, t_sent, rtol=0, atol=1e-9)
            np.testing.assert_array_equal(values[:, :2], sent[key][:, b])  # float64, bit-exact
        _, _, torque = temporal(ents[f"{root}/torque"], "Scalars:scalars")  # tau, then +/- limits
        lim = batch.info.torque_limits
        np.testing.assert_array_equal(np.unique(torque[:, 2:], axis=0), [[lim[0], -lim[0], lim[1], -lim[1]]])
        if np.isnan(sent["lyapunov"][:, b]).all():  # rollout 2 has no lifted state
            assert len(temporal(ents[f"{root}/lyapunov/value"], "Scalars:scalars")[0]) == 0
            continue
        _, _, lyap = temporal(ents[f"{root}/lyapunov/value"], "Scalars:scalars")
        np.testing.assert_array_equal(lyap[:, 0], sent["lyapunov"][:, b])
        _, _, log10 = temporal(ents[f"{root}/lyapunov/log10"], "Scalars:scalars")
        np.testing.assert_allclose(10 ** log10[:, 0], sent["lyapunov"][:, b], rtol=1e-12)
    assert np.abs(sent["tau"]).max(axis=(0, 1)) == pytest.approx(batch.info.torque_limits)  # saturated


def test_logged_geometry_and_poses_reproduce_mujoco_capsules(batch, recording):
    """Body Transform3D o capsule pose, composed from the file, lands on MuJoCo's geom endpoints."""
    _, ents = recording
    model = batch.arm.model
    for b, name in enumerate(batch.info.names):
        root = rollout_root("pd", name)
        for body, radius, length in (("upper_arm", 0.025, 0.30), ("forearm", 0.02, 0.25)):
            caps = ents[f"{root}/arm/{body}/capsules"]
            assert static(caps, "Capsules3D:radii") == pytest.approx([radius])
            assert static(caps, "Capsules3D:lengths") == pytest.approx([length])
            offset = np.array(static(caps, "Capsules3D:translations")[0])
            rot_geom = Rotation.from_quat(static(caps, "Capsules3D:quaternions")[0])
            _, _, trans = temporal(ents[f"{root}/arm/{body}"], "Transform3D:translation")
            _, _, quat = temporal(ents[f"{root}/arm/{body}"], "Transform3D:quaternion")
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, body)
            for k, world in enumerate(batch.geom_world):
                rot_body = Rotation.from_quat(quat[k, 0])
                start = trans[k, 0] + rot_body.apply(offset)
                end = start + (rot_body * rot_geom).apply([0, 0, length])
                axis = world["geom_xmat"][b, g].reshape(3, 3)[:, 2]
                centre = world["geom_xpos"][b, g]
                np.testing.assert_allclose(start, centre - axis * length / 2, atol=2e-6)
                np.testing.assert_allclose(end, centre + axis * length / 2, atol=2e-6)
        hub = ents[f"{root}/arm/base/cylinders"]
        assert static(hub, "Cylinders3D:radii") == pytest.approx([0.035])
        assert static(hub, "Cylinders3D:lengths") == pytest.approx([0.04])
    assert not any("board" in e for e in ents)  # the visual plane is skipped, not mis-drawn
    assert "/" in ents  # view coordinates: the vertical board's gravity is -y, so y is up
    up = static(ents["/"], "ViewCoordinates:xyz")
    assert up == [rr.ViewCoordinates.RIGHT_HAND_Y_UP.as_arrow_array().to_pylist()[0]]


def test_trace_demo_goal_and_final_path(batch, recording):
    _, ents = recording
    ee = np.array([s.ee for s in batch.steps])  # (T, B, 2)
    trace_colors = set()
    for b, name in enumerate(batch.info.names):
        root = rollout_root("pd", name)
        _, _, seg = temporal(ents[f"{root}/ee_trace"], "LineStrips3D:strips")  # (T, 1, 2, 3)
        _, _, colors = temporal(ents[f"{root}/ee_trace"], "LineStrips3D:colors")
        assert len(np.unique(colors)) == 1 and colors.shape == (len(ee), 1)  # one colour per rollout
        trace_colors.add(int(colors[0, 0]))
        np.testing.assert_allclose(seg[:, 0, 1, :2], ee[:, b], atol=1e-6)  # each segment ends at ee_k
        np.testing.assert_allclose(seg[1:, 0, 0, :2], ee[:-1, b], atol=1e-6)  # and starts at ee_{k-1}
        steps, _, path = temporal(ents[f"{root}/ee_path"], "LineStrips3D:strips")
        assert list(steps) == [batch.steps[-1].step]
        np.testing.assert_allclose(path[0, 0, :, :2], ee[:, b], atol=1e-6)
        np.testing.assert_allclose(
            np.array(static(ents[f"{root}/demo"], "LineStrips3D:strips")[0])[:, :2], batch.info.demo_ee, atol=1e-6
        )
        np.testing.assert_allclose(
            static(ents[f"{root}/goal"], "Points3D:positions")[0][:2], batch.info.goal_xy, atol=1e-6
        )
    assert len(trace_colors) == len(batch.info.names)  # ...and a different one for each


def test_scores_and_blueprint(batch, recording):
    path, ents = recording
    scores = default_scores(batch)
    for name, score in zip(batch.info.names, scores):
        rb = ents[f"{rollout_root('pd', name)}/scores"][0]
        assert rb.column("final_distance_mm").to_pylist() == [[score["final_distance_mm"]]]
        assert rb.column("converged").to_pylist() == [[score["converged"]]]
    assert any(s["converged"] for s in scores)
    table = static(ents["/scores/pd"], "TextDocument:text")[0]
    assert all(name in table for name in batch.info.names) and "final_distance_mm" in table
    reader = RrdReader(path)
    assert [r.recording_id for r in reader.recordings()] == ["test-rec"]
    assert len(reader.blueprints()) == 1
    views, queries, timeline, series_names = set(), [], None, []
    for chunk in reader.stream(store=reader.blueprints()[0]):
        rb = chunk.to_record_batch()
        if "SeriesLines:names" in rb.schema.names:  # view defaults: the legend costs nothing per rollout
            series_names.append(tuple(rb.column("SeriesLines:names").to_pylist()[0]))
        if "ViewBlueprint:class_identifier" in rb.schema.names:
            views |= set(rb.column("ViewBlueprint:class_identifier").to_pylist()[0])
        if "ViewContents:query" in rb.schema.names:
            queries += rb.column("ViewContents:query").to_pylist()[0]
        if "TimePanelBlueprint:timeline" in rb.schema.names:
            timeline = rb.column("TimePanelBlueprint:timeline").to_pylist()[0]
    assert {"3D", "TimeSeries", "TextDocument"} <= views
    for name in batch.info.names:
        assert f"{rollout_root('pd', name)}/torque" in queries
        assert f"{rollout_root('pd', name)}/lyapunov/value" in queries
    assert timeline == ["sim_time"]
    assert TORQUE_SERIES in series_names and ("q shoulder", "q elbow") in series_names


def test_file_appears_only_at_close_and_atomically(batch, tmp_path):
    path = tmp_path / "out.rrd"
    path.write_bytes(b"previous run")
    obs = RerunObserver(RerunConfig(path=path, chunk_steps=8))
    drive(obs, batch)
    assert path.read_bytes() == b"previous run"  # old file untouched until the new one is complete
    assert len(list(tmp_path.glob(".out.*.rrd.part"))) == 1
    assert obs.close() == path and obs.close() == path  # idempotent
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.rrd"]
    assert RrdReader(path).store() is not None  # footer/manifest present: the file is complete
    with pytest.raises(ConfigError, match="closed"):
        obs.on_start(batch.info)


def test_bad_input_is_rejected_and_loses_nothing(batch, tmp_path):
    path = tmp_path / "bad.rrd"
    obs = RerunObserver(RerunConfig(path=path))
    with pytest.raises(ConfigError, match="before on_start"):
        obs.on_step(batch.steps[0])
    obs.on_start(batch.info)
    good = batch.steps[0]
    with pytest.raises(DataShapeError, match=r"RolloutStep.tau must have shape \(3, 2\)"):
        obs.on_step(type(good)(**{**good.__dict__, "tau": good.tau[:2]}))
    for step in batch.steps:
        obs.on_step(step)
    obs.on_end(default_scores(batch))
    obs.close()
    _, _, tau = temporal(read_rrd(path)[f"{rollout_root('pd', batch.info.names[0])}/torque"], "Scalars:scalars")
    assert len(tau) == len(batch.steps)


def test_repeated_names_get_a_suffix_not_an_error(tmp_path):
    """Logging must never abort an evaluation: the same label + names twice are kept apart."""
    sim, path = simulate_batch(8), tmp_path / "twice.rrd"
    with RerunObserver(RerunConfig(path=path)) as obs:
        drive(obs, sim)
        with pytest.warns(RuntimeWarning, match="already used"):
            drive(obs, sim)
    ents = read_rrd(path)
    for name in sim.info.names:
        for root in (rollout_root("pd", name), rollout_root("pd", name) + "_2"):
            assert len(temporal(ents[f"{root}/torque"], "Scalars:scalars")[0]) == len(sim.steps)
    table = static(ents["/scores/pd"], "TextDocument:text")[0]
    assert f"| {sim.info.names[0]} |" in table and f"| {sim.info.names[0]}_2 |" in table


def test_two_policies_share_one_recording(tmp_path):
    path = tmp_path / "two.rrd"
    first, second = simulate_batch(20, label="bc"), simulate_batch(20, label="m2-coupling")
    with RerunObserver(RerunConfig(path=path)) as obs:
        drive(obs, first)
        drive(obs, second)
    ents = read_rrd(path)
    for label in ("bc", "m2-coupling"):
        assert f"/scores/{label}" in ents
        assert all(f"{rollout_root(label, n)}/torque" in ents for n in first.info.names)
    reader = RrdReader(path)
    assert len(reader.blueprints()) == 1  # one blueprint, sent at close with every rollout
    wanted = {f"{rollout_root(lbl, first.info.names[0])}/torque" for lbl in ("bc", "m2-coupling")}
    assert wanted <= set(blueprint_queries(reader, reader.blueprints()[0]))


def test_welded_base_gets_one_static_transform(batch, recording):
    _, ents = recording
    root = rollout_root("pd", batch.info.names[0])
    base = ents[f"{root}/arm/base"]
    assert all("step" not in rb.schema.names for rb in base)  # never re-sent per step
    np.testing.assert_allclose(static(base, "Transform3D:translation")[0], batch.steps[0].xpos[0, 1])


def test_dead_rollout_stops_logging_at_its_failure(tmp_path):
    """The engine NaNs a failed rollout's state (and xpos/xquat): those rows are dropped, others kept."""
    sim = simulate_batch(30)
    dead_from = 12
    steps = []
    for step in sim.steps:
        if step.step >= dead_from:
            arrays = {k: np.array(getattr(step, k), dtype=float) for k in ("q", "qd", "ee", "xpos", "xquat")}
            for a in arrays.values():
                a[1] = np.nan
            step = type(step)(**{**step.__dict__, **arrays})
        steps.append(step)
    path = tmp_path / "dead.rrd"
    with RerunObserver(RerunConfig(path=path, chunk_steps=7)) as obs:
        drive(obs, type(sim)(info=sim.info, steps=steps, arm=sim.arm, geom_world=sim.geom_world))
    ents = read_rrd(path)
    alive, dead = (rollout_root("pd", n) for n in sim.info.names[:2])
    for leaf, comp in (
        ("joints/q", "Scalars:scalars"),
        ("arm/forearm", "Transform3D:translation"),
        ("ee_trace", "LineStrips3D:strips"),
    ):
        assert len(temporal(ents[f"{alive}/{leaf}"], comp)[0]) == len(sim.steps)
        assert list(temporal(ents[f"{dead}/{leaf}"], comp)[0]) == list(range(1, dead_from))
    _, _, path_pts = temporal(ents[f"{dead}/ee_path"], "LineStrips3D:strips")
    assert path_pts.shape[2] == dead_from - 1 and np.isfinite(path_pts).all()


def test_log_every_keeps_every_nth_step(tmp_path):
    sim, path = simulate_batch(20), tmp_path / "every.rrd"
    with RerunObserver(RerunConfig(path=path, log_every=3)) as obs:
        drive(obs, sim)
    steps, _, tau = temporal(read_rrd(path)[f"{rollout_root('pd', sim.info.names[0])}/torque"], "Scalars:scalars")
    np.testing.assert_array_equal(steps, [s.step for s in sim.steps[::3]])
    np.testing.assert_array_equal(tau[:, :2], [s.tau[0] for s in sim.steps[::3]])


def test_forgotten_close_still_finalizes_the_file(tmp_path):
    """Dropping the observer without close() (e.g. an exception in the caller) still lands the .rrd."""
    import gc

    sim, path = simulate_batch(5), tmp_path / "forgotten.rrd"
    obs = RerunObserver(RerunConfig(path=path))
    drive(obs, sim)
    del obs
    gc.collect()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["forgotten.rrd"]
    assert RrdReader(path).store() is not None
