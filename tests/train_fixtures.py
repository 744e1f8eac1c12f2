"""Shared test data for the training tests: a tiny real recording (MuJoCo expert -> MCAP), made once
per session through record-demos' own API, and small trained runs built from it."""

from __future__ import annotations

import tempfile
from pathlib import Path

_CACHE: dict[str, Path] = {}

SHAPE = "Angle"
DEMOS = (0, 1, 2)


def tiny_demos() -> Path:
    """DIR/Angle with demos 0..2, each clean + noise0 + perturb0 + goal0 (12 MCAP files)."""
    if "demos" not in _CACHE:
        from arm_imitation.data.augment import AugmentConfig
        from arm_imitation.data.recorder import DemoRecorder
        from arm_imitation.data.settings import RecordConfig

        out = Path(tempfile.mkdtemp(prefix="arm_imitation_train_demos_"))
        cfg = RecordConfig(augment=AugmentConfig(n_noise=1, n_perturb=1, n_goal=1, goal_duration=1.5))
        rec = DemoRecorder(cfg)
        for k in DEMOS:
            rec.record(SHAPE, k, out)
        _CACHE["demos"] = out
    return _CACHE["demos"]


def tiny_settings(out: Path, **kw):
    """Fast TrainSettings on the tiny demos: the paper's one loop (no validation or rounds), a small
    lifted space, a few dozen iterations."""
    from arm_imitation.learn.config import TrainSettings
    from arm_imitation.learn.policies import PAPER_RECIPE

    base = dict(
        PAPER_RECIPE,
        demo_dir=tiny_demos() / SHAPE,
        out=Path(out),
        n_z=8,
        max_iters=30,
        patience=0,
        progress=False,
        lr=3e-3,
        warmup=20,
    )
    base.update(kw)
    return TrainSettings(**base)


def trained_run(name: str, **kw) -> Path:
    """A finished run directory, trained once per session per name."""
    if name not in _CACHE:
        from arm_imitation.learn.training import train

        out = Path(tempfile.mkdtemp(prefix=f"arm_imitation_run_{name}_")) / "run"
        code, _ = train(tiny_settings(out, **kw))
        assert code == 0
        _CACHE[name] = out
    return _CACHE[name]
