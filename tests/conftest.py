"""Test-wide environment: headless MuJoCo, no Rerun telemetry."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RERUN_TELEMETRY_ENABLED", "false")
os.environ.setdefault("RERUN_ANALYTICS", "false")


import pytest  # noqa: E402
import torch  # noqa: E402


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Tiny tensor problems run faster, and far more predictably on 2 shared cores, on one thread."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
