"""Test-wide environment: headless MuJoCo, no Rerun telemetry."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RERUN_TELEMETRY_ENABLED", "false")
os.environ.setdefault("RERUN_ANALYTICS", "false")
