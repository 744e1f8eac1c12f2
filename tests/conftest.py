"""Test-wide environment: headless MuJoCo, no Rerun telemetry."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RERUN_TELEMETRY_ENABLED", "false")
os.environ.setdefault("RERUN_ANALYTICS", "false")


import signal  # noqa: E402

import pytest  # noqa: E402
import torch  # noqa: E402


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Tiny tensor problems run faster, and far more predictably on 2 shared cores, on one thread."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def local_ray():
    """One local Ray (2 CPUs) for every test that needs it, started once; the SIGINT/SIGTERM handlers
    that ray.init installs are put back at once (the training tests check their own handlers)."""
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    import ray

    handlers = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    for sig, handler in handlers.items():
        signal.signal(sig, handler)
    yield ray
    if started:
        ray.shutdown()
