"""Rerun sinks: config validation, the missing-viewer fallback, serving, and a real headless receiver.

The receiver is the Rerun CLI itself (`rerun --port P --save F`, no viewer window), started and
stopped by PID; nothing here spawns a viewer or connects to a port nobody listens on, except the
fallback test, which checks that exactly that returns fast and still writes the file.
"""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import rerun_cli
from rerun_fixtures import drive, free_port, read_rrd, simulate_batch, temporal

from arm_imitation.errors import ConfigError
from arm_imitation.viz.layout import rollout_root
from arm_imitation.viz.observer import RerunConfig, RerunObserver, ViewerUnavailableWarning
from arm_imitation.viz.sinks import parse_grpc_url, port_listening

# The CLI binary itself, not the .venv/bin/rerun Python wrapper (which would be the PID we signal).
RERUN_EXE = str(Path(rerun_cli.__file__).parent / "rerun")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"mode": "stream"}, r"\['save', 'spawn', 'connect', 'serve'\]"),
        ({"spawn_timeout": 0}, "spawn_timeout"),
        ({"path": "out.mcap"}, "must end in '.rrd'"),
        ({"mode": "connect", "url": "http://localhost:9876"}, "rerun\\+http"),
        ({"mode": "connect", "url": "rerun+http://localhost:9876/other"}, "/proxy"),
        ({"chunk_steps": 0}, "chunk_steps"),
        ({"log_every": 1.5}, "log_every"),
        ({"probe_timeout": "fast"}, "probe_timeout"),
        ({"serve_port": 70000}, "serve_port"),
        ({"application_id": ""}, "application_id"),
    ],
)
def test_config_validation_names_the_field(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        RerunConfig(**kwargs)


def test_connect_to_missing_viewer_warns_and_saves_fast(tmp_path):
    path, url = tmp_path / "fallback.rrd", f"rerun+http://127.0.0.1:{free_port()}/proxy"
    small = simulate_batch(10)
    start = time.perf_counter()
    with pytest.warns(ViewerUnavailableWarning, match="no Rerun viewer listening"):
        obs = RerunObserver(RerunConfig(mode="connect", url=url, path=path))
    assert obs.viewer_url is None
    drive(obs, small)
    obs.close()
    assert time.perf_counter() - start < 1.0
    assert f"{rollout_root('pd', small.info.names[0])}/torque" in read_rrd(path)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the display check is the Linux one")
def test_spawn_without_a_display_warns_and_saves_fast(tmp_path, monkeypatch):
    """No viewer is started here: without a display the viewer option falls back to the file."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path, small, start = tmp_path / "spawned.rrd", simulate_batch(10), time.perf_counter()
    with pytest.warns(ViewerUnavailableWarning, match="no desktop display"):
        obs = RerunObserver(RerunConfig(mode="spawn", serve_port=free_port(), path=path))
    assert obs.viewer_url is None
    drive(obs, small)
    obs.close()
    assert time.perf_counter() - start < 1.0
    assert f"{rollout_root('pd', small.info.names[0])}/torque" in read_rrd(path)


def test_recording_gets_the_mode_of_every_other_output(tmp_path):
    old = os.umask(0o022)
    try:
        with RerunObserver(RerunConfig(path=tmp_path / "mode.rrd")) as obs:
            drive(obs, simulate_batch(5))
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "mode.rrd").stat().st_mode) == 0o644
    assert not list(tmp_path.glob(".*.part"))


def test_serve_mode_hands_the_whole_recording_to_a_late_viewer(tmp_path):
    """--serve: a gRPC proxy on our port; a receiver connecting AFTER the run still gets everything."""
    port, path, late = free_port(), tmp_path / "served.rrd", tmp_path / "late.rrd"
    small = simulate_batch(10)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ViewerUnavailableWarning)
        obs = RerunObserver(RerunConfig(mode="serve", serve_port=port, path=path))
    assert obs.viewer_url == f"rerun+http://127.0.0.1:{port}/proxy"
    assert port_listening("127.0.0.1", port, 1.0)
    with pytest.warns(ViewerUnavailableWarning, match="already in use"):
        RerunObserver(RerunConfig(mode="serve", serve_port=port, path=tmp_path / "busy.rrd")).close()
    drive(obs, small)
    start = time.perf_counter()
    obs.hold_open(0.1)
    assert 0.1 <= time.perf_counter() - start < 1.0
    proc = _receiver([obs.viewer_url, "--save", str(late)])  # pulls from our proxy
    try:
        _wait_received(late, f"{rollout_root('pd', small.info.names[2])}/joints/q", len(small.steps))
    finally:
        _stop(proc)
        obs.close()
    assert f"{rollout_root('pd', small.info.names[0])}/joints/q" in read_rrd(path)


def _receiver(args: list[str]) -> subprocess.Popen:
    """The Rerun CLI (no viewer window with --save) on a free local port of its own."""
    return subprocess.Popen(
        [RERUN_EXE, "--bind", "127.0.0.1", "--port", str(free_port()), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _wait_listening(port: int, proc, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not port_listening("127.0.0.1", port, 0.1):
        assert proc.poll() is None, proc.communicate()[0]
        assert time.monotonic() < deadline, "headless rerun receiver did not start"
        time.sleep(0.05)


def _stop(proc) -> None:
    """SIGINT (the receiver then closes its .rrd), kill if it does not exit."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)


def _wait_received(path: Path, entity: str, rows: int, timeout: float = 10.0) -> None:
    """Poll the receiver's growing .rrd until ``entity`` has ``rows`` rows (it writes asynchronously)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                if path.exists() and len(temporal(read_rrd(path)[entity], "Scalars:scalars")[0]) >= rows:
                    return
        except Exception:  # noqa: BLE001 - a partially written file: try again
            pass
        time.sleep(0.05)
    raise AssertionError(f"receiver did not write {rows} rows of {entity} within {timeout} s")


def test_streams_to_a_headless_receiver(tmp_path):
    """`rerun --port P --save F` is a headless gRPC server that writes what it receives."""
    port, received, local = free_port(), tmp_path / "received.rrd", tmp_path / "local.rrd"
    proc = subprocess.Popen(
        [RERUN_EXE, "--bind", "127.0.0.1", "--port", str(port), "--save", str(received)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )  # our port: we connect
    try:
        _wait_listening(port, proc)
        small = simulate_batch(15)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        with warnings.catch_warnings():
            warnings.simplefilter("error", ViewerUnavailableWarning)
            with RerunObserver(RerunConfig(mode="connect", url=url, path=local, flush_every_s=1e-6)) as obs:
                assert obs.viewer_url == url
                drive(obs, small)
        root = rollout_root("pd", small.info.names[1])
        _wait_received(received, f"{root}/torque", len(small.steps))
    finally:
        _stop(proc)
    for path in (received, local):  # streamed AND kept locally
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the receiver's file has no footer (legacy scan): fine
            ents = read_rrd(path)
        assert f"{root}/arm/forearm/capsules" in ents and f"{root}/lyapunov/value" in ents
        _, _, tau = temporal(ents[f"{root}/torque"], "Scalars:scalars")
        np.testing.assert_array_equal(tau[:, :2], np.array([s.tau[1] for s in small.steps]))


def test_grpc_url_parsing():
    assert parse_grpc_url("rerun+http://127.0.0.1:9877/proxy") == ("127.0.0.1", 9877)
    assert parse_grpc_url("rerun+http://viewer.local/proxy") == ("viewer.local", 9876)
    assert parse_grpc_url("rerun+https://example.org/proxy") == ("example.org", 443)
    with pytest.raises(ConfigError, match="Port out of range"):
        parse_grpc_url("rerun+http://host:99999/proxy")
    with pytest.raises(ConfigError, match="scheme one of"):
        parse_grpc_url("grpc://host:9876/proxy")
