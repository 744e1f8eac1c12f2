"""What loading and evaluation read from a run's config.json, checked field by field."""

from __future__ import annotations

from arm_imitation.learn.config import ALPHAS
from arm_imitation.learn.policies import METHODS
from arm_imitation.settings import finite_numbers
from arm_imitation.task.lasa import SHAPES
from arm_imitation.task.state import STATE_SPACES


def _matrix(v, rows: int, cols: int) -> bool:
    return isinstance(v, list) and len(v) == rows and all(finite_numbers(r, cols) for r in v)


def _files(v) -> bool:
    return isinstance(v, list) and all(
        isinstance(f, dict) and isinstance(f.get("name"), str) and isinstance(f.get("sha256"), str) for f in v
    )


_RUN_CONFIG_RULES = (
    ("method", "one of " + str(list(METHODS)), lambda v: v in METHODS),
    ("state_space", "one of " + str(list(STATE_SPACES)), lambda v: v in STATE_SPACES),
    ("alpha", f"null or one of {list(ALPHAS)}", lambda v: v is None or v in ALPHAS),
    ("linear_offset", "null, true or false", lambda v: v is None or isinstance(v, bool)),
    ("model", "an object", lambda v: isinstance(v, dict)),
    ("normalization.x_scale", "4 finite numbers > 0", lambda v: finite_numbers(v, 4, positive=True)),
    ("normalization.u_scale", "2 finite numbers > 0", lambda v: finite_numbers(v, 2, positive=True)),
    ("u_eq", "2 finite numbers", lambda v: finite_numbers(v, 2)),
    ("u_eq_n", "2 finite numbers", lambda v: finite_numbers(v, 2)),
    ("plant.shape", "a LASA shape name", lambda v: v in SHAPES),
    ("plant.variant", "a string", lambda v: isinstance(v, str)),
    (
        "plant.joint_names",
        "2 strings",
        lambda v: isinstance(v, list) and len(v) == 2 and all(isinstance(x, str) for x in v),
    ),
    ("plant.q_goal", "2 finite numbers", lambda v: finite_numbers(v, 2)),
    ("plant.goal_xy", "2 finite numbers", lambda v: finite_numbers(v, 2)),
    ("plant.task_map", "a 5 x 2 matrix of finite numbers", lambda v: _matrix(v, 5, 2)),
    ("plant.torque_limits", "2 finite numbers > 0", lambda v: finite_numbers(v, 2, positive=True)),
    ("plant.control_period", "a number > 0", lambda v: finite_numbers([v], 1, positive=True)),
    ("hyper.seed", "an integer", lambda v: isinstance(v, int) and not isinstance(v, bool)),
    (
        "data.holdout",
        "a list of demo indices >= 0",
        lambda v: (
            isinstance(v, list) and all(isinstance(k, int) and not isinstance(k, bool) and 0 <= k < 10**6 for k in v)
        ),
    ),
    ("data.files", "a list of {name, sha256}", _files),
    ("data.demo_dir", "null or a path string", lambda v: v is None or (isinstance(v, str) and "\0" not in v)),
)


def run_config_problems(config: dict) -> list[str]:
    """Every field of a run config (config.json) that is missing or not what loading and evaluation
    read (types, lengths, finiteness, scales > 0, a LASA shape); [] when all are sound."""
    out = []
    for path, want, ok in _RUN_CONFIG_RULES:
        node, present = config, True
        for key in path.split("."):
            if not isinstance(node, dict) or key not in node:
                present = False
                break
            node = node[key]
        if not present:
            out.append(f"{path}: missing (expected {want})")
        elif not ok(node):
            shown = repr(node)
            out.append(f"{path}: {shown[:60] + '...' if len(shown) > 60 else shown} (expected {want})")
    return out
