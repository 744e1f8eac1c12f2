"""Benchmark building the arm's MJCF three ways, and check which ones compile to the same model.

* ``xml.etree`` (``arm_imitation.sim.arm.build_xml``, what the package uses): text + compile;
* ``dm_control.mjcf`` (the earlier builder, kept here as the baseline): text + compile;
* ``mujoco.MjSpec``: the same edits on MuJoCo's own spec, compiled directly and through its XML text.

Every model is compared, array by array (515 arrays of ``MjModel`` and ``opt``), with the model
compiled from the dm_control text; a builder whose attached text does not recompile to that model
is listed with its largest difference.

    .venv/bin/python tools/bench_build_mjcf.py [--reps 20]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import mujoco
import numpy as np
from timing import best_per_call

os.environ.setdefault("MUJOCO_GL", "egl")

from arm_imitation.sim.arm import EE_SITE, JOINT_NAMES, LINK_BODIES, MODEL_DIR, SCENE_FILES, ArmConfig, build_xml


def dm_control_xml(config: ArmConfig) -> str:
    """The baseline: the scene edited through dm_control.mjcf's named lookups."""
    from dm_control import mjcf

    root = mjcf.from_path(str(MODEL_DIR / SCENE_FILES[config.variant]))
    root.option.timestep = config.timestep
    for i, body in enumerate(LINK_BODIES):
        geom = root.find("geom", body)
        geom.fromto, geom.size, geom.mass = (
            [0, 0, 0, config.link_lengths[i], 0, 0],
            [config.link_radii[i]],
            config.masses[i],
        )
        joint = root.find("joint", JOINT_NAMES[i])
        joint.damping, joint.range = config.joint_damping[i], list(config.joint_ranges[i])
        limit = config.torque_limits[i]
        root.find("actuator", JOINT_NAMES[i]).ctrlrange = [-limit, limit]
    root.find("body", "forearm").pos = [config.link_lengths[0], 0, 0]
    root.find("site", EE_SITE).pos = [config.link_lengths[1], 0, 0]
    return root.to_xml_string()


def mjspec(config: ArmConfig) -> mujoco.MjSpec:
    """The same edits on ``mujoco.MjSpec`` (which resolves the include itself)."""
    spec = mujoco.MjSpec.from_file(str(MODEL_DIR / SCENE_FILES[config.variant]))
    spec.option.timestep = config.timestep
    for i, body in enumerate(LINK_BODIES):
        geom = spec.geom(body)
        geom.fromto, geom.size, geom.mass = (
            [0, 0, 0, config.link_lengths[i], 0, 0],
            [config.link_radii[i], 0, 0],
            config.masses[i],
        )
        joint = spec.joint(JOINT_NAMES[i])
        joint.damping, joint.range = [config.joint_damping[i], 0, 0], list(config.joint_ranges[i])
        spec.actuator(JOINT_NAMES[i]).ctrlrange = [-config.torque_limits[i], config.torque_limits[i]]
    spec.body("forearm").pos = [config.link_lengths[0], 0, 0]
    spec.site(EE_SITE).pos = [config.link_lengths[1], 0, 0]
    return spec


def model_arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Every numpy array of ``model`` and of ``model.opt``."""
    out = {}
    for owner, prefix in ((model, ""), (model.opt, "opt.")):
        for name in dir(owner):
            if not name.startswith("_"):
                value = getattr(owner, name, None)
                if isinstance(value, np.ndarray | float | int) and not isinstance(value, bool):
                    out[prefix + name] = np.asarray(value)
    return out


def differences(a: mujoco.MjModel, b: mujoco.MjModel) -> dict[str, float]:
    """{array: largest |a − b|} for the arrays of ``a`` and ``b`` that are not bitwise equal."""
    fa, fb = model_arrays(a), model_arrays(b)
    out = {}
    for name, x in fa.items():
        y = fb.get(name)
        if y is None or x.shape != y.shape or x.tobytes() != y.tobytes():
            same_shape = y is not None and x.shape == y.shape and x.dtype.kind in "fi"
            out[name] = float(np.max(np.abs(x.astype(float) - y.astype(float)))) if same_shape else float("nan")
    return out


def verdict(ref: mujoco.MjModel, model: mujoco.MjModel) -> str:
    """'identical model', or which physical arrays differ (largest first) and whether the material order does."""
    diff = differences(ref, model)
    physics = {k: v for k, v in diff.items() if not k.startswith(_VISUAL)}
    parts = [f"{k} {v:.2g}" for k, v in sorted(physics.items(), key=lambda kv: -np.nan_to_num(kv[1]))[:4]]
    if len(diff) > len(physics):
        parts.append("material order")
    return "identical model" if not diff else "differs: " + ", ".join(parts)


_VISUAL = ("mat_", "name_", "names_map", "geom_matid", "site_matid")


def best_ms(fn, reps: int) -> float:
    return 1e3 * best_per_call(fn, reps, repeats=3)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--reps", type=int, default=20, help="builds per timing (best of 3 repeats)")
    args = p.parse_args(argv)
    t = time.perf_counter()
    import dm_control.mjcf  # noqa: F401  (its import is part of the baseline's cost)

    print(f"import dm_control.mjcf: {1e3 * (time.perf_counter() - t):.0f} ms (not needed by xml.etree / MjSpec)")
    configs = {
        "vertical": ArmConfig(),
        "table": ArmConfig(variant="table"),
        "custom": ArmConfig(link_density=1234.5, timestep=0.0025),
    }
    for label, cfg in configs.items():
        ref = mujoco.MjModel.from_xml_string(dm_control_xml(cfg))
        builders = {
            "dm_control.mjcf text + compile": lambda c=cfg: mujoco.MjModel.from_xml_string(dm_control_xml(c)),
            "xml.etree text + compile": lambda c=cfg: mujoco.MjModel.from_xml_string(build_xml(c)),
            "MjSpec compile (no text)": lambda c=cfg: mjspec(c).compile(),
            "MjSpec text + compile": lambda c=cfg: mujoco.MjModel.from_xml_string(mjspec(c).to_xml()),
        }
        times = {name: best_ms(build, args.reps) for name, build in builders.items()}
        base = times["dm_control.mjcf text + compile"]
        print(f"\n[{label}] arm")
        for name, build in builders.items():
            ratio = base / times[name]
            print(f"  {name:32s} {times[name]:7.2f} ms  ({ratio:5.1f}x vs dm_control)  {verdict(ref, build())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
