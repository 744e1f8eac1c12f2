"""Where a Rerun recording goes: an .rrd file, a viewer started for it, a running viewer (gRPC
client) or a served gRPC proxy.

A missing viewer must neither hang the run nor lose it. So the .rrd file is ALWAYS written (to a
temp file next to the target, with the usual file mode, renamed atomically when the recording
closes), a viewer URL is probed with a short TCP connect before the gRPC sink is attached (Rerun's
own client would otherwise retry for seconds and drop the data), a viewer is only started where a
desktop display exists, and any failure to start, reach or serve a viewer degrades to file-only with
a :class:`ViewerUnavailableWarning`.
"""

from __future__ import annotations

import os
import shutil
import socket
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

import rerun as rr

from arm_imitation.atomic import file_mode
from arm_imitation.errors import ConfigError

MODES = ("save", "spawn", "connect", "serve")
URL_SCHEMES = {"rerun": 9876, "rerun+http": 9876, "rerun+https": 443}
DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"


class ViewerUnavailableWarning(UserWarning):
    """No viewer/proxy could be reached or served; the recording goes to the .rrd file only."""


def parse_grpc_url(url: str) -> tuple[str, int]:
    """(host, port) of a Rerun gRPC URL ``rerun+http://host:port/proxy``; ConfigError if malformed."""
    try:
        parts = urlsplit(str(url))
        port = parts.port
    except ValueError as exc:
        raise ConfigError(f"invalid Rerun URL {url!r}: {exc}") from exc
    if parts.scheme not in URL_SCHEMES or parts.path != "/proxy" or not parts.hostname:
        raise ConfigError(
            f"Rerun URL must look like {DEFAULT_URL!r} (scheme one of {sorted(URL_SCHEMES)}, "
            f"path '/proxy'), got {url!r}"
        )
    return parts.hostname, port if port is not None else URL_SCHEMES[parts.scheme]


def port_listening(host: str, port: int, timeout: float) -> bool:
    """True if a TCP connect to ``host:port`` succeeds within ``timeout`` seconds."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


@dataclass(frozen=True)
class RerunConfig:
    """Where and how the rollout recording is written/streamed.

    Attributes:
        mode: "save" (.rrd only), "spawn" (start a desktop viewer on ``serve_port`` and stream to
            it + .rrd), "connect" (stream to a running viewer at ``url`` + .rrd) or "serve" (host a
            gRPC proxy on ``serve_port`` that viewers connect to + .rrd).
        path: the .rrd file, always written (the fallback when no viewer is reachable).
        url: viewer gRPC URL for "connect".
        serve_port: TCP port of the gRPC proxy for "serve"; ``web_port``: also host the web viewer there.
        application_id / recording_id: Rerun store identity (recording_id None -> random UUID).
        probe_timeout: seconds for the TCP probe of ``url``.
        spawn_timeout: seconds a started viewer has to listen before the recording goes on without it.
        chunk_steps: control steps buffered before one ``send_columns`` per entity and rollout.
        log_every: log every n-th control step only (smaller files for big batches; 1 = all).
        flush_every_s: with a viewer attached, also send the buffer after this many wall seconds.
        flush_timeout: seconds to wait for sinks to drain at close.
    """

    mode: str = "save"
    path: str | os.PathLike = "rollouts.rrd"
    url: str = DEFAULT_URL
    serve_port: int = 9876
    web_port: int | None = None
    application_id: str = "arm_imitation"
    recording_id: str | None = None
    probe_timeout: float = 0.25
    spawn_timeout: float = 5.0
    chunk_steps: int = 500
    log_every: int = 1
    flush_every_s: float = 1.0
    flush_timeout: float = 10.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"Rerun mode must be one of {list(MODES)}, got {self.mode!r}")
        if not str(self.path).endswith(".rrd"):
            raise ConfigError(f"Rerun path must end in '.rrd', got {str(self.path)!r}")
        object.__setattr__(self, "path", Path(self.path))
        if self.mode == "connect":
            parse_grpc_url(self.url)
        for name in ("serve_port", "web_port"):
            port = getattr(self, name)
            if port is not None and not (isinstance(port, int) and 0 < port < 65536):
                raise ConfigError(f"{name} must be an int in 1..65535, got {port!r}")
        if not self.application_id or not isinstance(self.application_id, str):
            raise ConfigError(f"application_id must be a non-empty string, got {self.application_id!r}")
        for name in ("chunk_steps", "log_every"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ConfigError(f"{name} must be an int >= 1, got {getattr(self, name)!r}")
        for name in ("probe_timeout", "spawn_timeout", "flush_every_s", "flush_timeout"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise ConfigError(f"{name} must be a number > 0 (seconds), got {value!r}")


def temp_rrd(path: Path) -> Path:
    """A fresh temp file in ``path``'s directory (created, so the name is ours) for an atomic write."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".rrd.part", dir=path.parent)
    try:
        os.fchmod(fd, file_mode())  # mkstemp makes 0600; the recording gets every output's mode
    finally:
        os.close(fd)
    return Path(tmp)


def viewer_executable() -> str | None:
    """The ``rerun`` viewer beside this interpreter (the venv's), else on PATH, else None."""
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.is_file() else shutil.which("rerun")


def desktop_missing() -> str | None:
    """Why no desktop viewer can start here (no display on Linux, no ``rerun`` executable), or None."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no desktop display (DISPLAY / WAYLAND_DISPLAY unset)"
    if viewer_executable() is None:
        return "no rerun executable"
    return None


def _spawned_sink(config: RerunConfig):
    """Start a desktop viewer on ``serve_port`` and the gRPC sink to it, or (None, None) with a warning."""
    url = f"rerun+http://127.0.0.1:{config.serve_port}/proxy"
    why = desktop_missing()
    if why is None:
        try:
            rr.spawn(port=config.serve_port, connect=False, executable_path=viewer_executable())
        except Exception as exc:  # noqa: BLE001 - any failure to start means: file only
            why = f"the viewer did not start ({exc})"
    if why is None:
        deadline = time.monotonic() + config.spawn_timeout
        while not port_listening("127.0.0.1", config.serve_port, config.probe_timeout):
            if time.monotonic() > deadline:
                why = f"the viewer did not listen on port {config.serve_port} within {config.spawn_timeout} s"
                break
            time.sleep(0.1)
    if why is not None:
        warnings.warn(
            f"cannot open a Rerun viewer: {why}; saving to {config.path} only "
            f"(open it later with `rerun {config.path}`)",
            ViewerUnavailableWarning,
            stacklevel=5,
        )
        return None, None
    return rr.GrpcSink(url), url


def _viewer_sink(config: RerunConfig):
    """The gRPC sink for ``config.mode`` and its viewer URL, or (None, None) with a warning."""
    if config.mode == "spawn":
        return _spawned_sink(config)
    if config.mode == "connect":
        host, port = parse_grpc_url(config.url)
        if port_listening(host, port, config.probe_timeout):
            return rr.GrpcSink(config.url), config.url
        warnings.warn(
            f"no Rerun viewer listening at {config.url}; saving to {config.path} only "
            f"(open it later with `rerun {config.path}`)",
            ViewerUnavailableWarning,
            stacklevel=4,
        )
        return None, None
    if config.mode == "serve":
        if port_listening("127.0.0.1", config.serve_port, config.probe_timeout):
            warnings.warn(
                f"port {config.serve_port} is already in use; not serving, saving to {config.path} only",
                ViewerUnavailableWarning,
                stacklevel=4,
            )
            return None, None
        sink = rr.GrpcServerSink(bind_ip="127.0.0.1", port=config.serve_port)
        return sink, sink.uri
    return None, None


def attach_sinks(rec: rr.RecordingStream, config: RerunConfig, tmp_path: Path) -> str | None:
    """Attach the file sink (to ``tmp_path``) and the viewer sink of ``config``; returns the viewer URL."""
    viewer, url = _viewer_sink(config)
    sinks = [rr.FileSink(str(tmp_path))] + ([viewer] if viewer is not None else [])
    rec.set_sinks(*sinks)
    if config.mode == "serve" and url is not None and config.web_port is not None:
        try:
            rr.serve_web_viewer(web_port=config.web_port, open_browser=False, connect_to=url)
        except Exception as exc:  # noqa: BLE001 - the web viewer is optional; the gRPC proxy still runs
            warnings.warn(
                f"could not host the web viewer on port {config.web_port}: {exc}",
                ViewerUnavailableWarning,
                stacklevel=3,
            )
    return url


def finalize_recording(rec: rr.RecordingStream, tmp: Path, path: Path, timeout: float) -> None:
    """Drain the sinks (at most ``timeout`` s), close the file (writes the RRD footer) and move it to
    ``path`` atomically; a failed drain warns with the time actually waited."""
    start = time.monotonic()
    try:
        rec.flush(timeout_sec=timeout)
    except Exception as exc:  # noqa: BLE001 - a stalled viewer must not cost us the file
        waited = time.monotonic() - start
        warnings.warn(
            f"Rerun sinks did not drain (gave up after {waited:.1f} s of at most {timeout:g} s: {exc}); "
            "the .rrd keeps what was written",
            ViewerUnavailableWarning,
            stacklevel=2,
        )
    rec.disconnect()
    if tmp.exists():
        os.replace(tmp, path)
