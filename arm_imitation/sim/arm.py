"""The MuJoCo two-link arm's description: a validated :class:`ArmConfig` turned into MJCF XML.

The MJCF files in ``models/two_link_arm/`` are the source of truth (menagerie style). ``build_xml``
loads the scene of the chosen gravity variant with ``dm_control.mjcf`` (which resolves the
``<include>``), rewrites link lengths, radii, masses, damping, joint ranges, torque limits and
timestep from the config through named element lookups, and serialises the result; the returned
string is exactly what gets compiled and attached to every recorded file.

Variants: ``"vertical"`` (scene.xml, gravity (0, -9.81, 0) in the arm plane, the default) and
``"table"`` (scene_table.xml, gravity (0, 0, -9.81) perpendicular to the arm plane).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")  # dm_control probes a GL backend on import; stay headless
from dm_control import mjcf

from arm_imitation.errors import ConfigError, SimulationError
from arm_imitation.task.kinematics import TwoLinkKinematics

MODEL_DIR = Path(__file__).resolve().parents[2] / "models" / "two_link_arm"
SCENE_FILES = {"vertical": "scene.xml", "table": "scene_table.xml"}
VARIANTS = tuple(SCENE_FILES)
JOINT_NAMES = ("shoulder", "elbow")
LINK_BODIES = ("upper_arm", "forearm")
EE_SITE = "end_effector"


def capsule_mass(radius: float, length: float, density: float) -> float:
    """Mass (kg) of a solid capsule: cylinder of ``length`` (m) plus two hemispherical caps."""
    return float(density * np.pi * radius**2 * (length + 4.0 * radius / 3.0))


def capsule_inertia(mass: float, radius: float, length: float) -> tuple[float, float]:
    """Principal inertias (kg m^2) of a solid capsule about its centre: (about its axis, across it).

    Mass is split between cylinder and caps by volume; each hemisphere's own inertia about its
    centroid (83/320 m r^2 across) is shifted by the parallel-axis theorem to length/2 + 3r/8.
    """
    v_cyl, v_caps = np.pi * radius**2 * length, 4.0 / 3.0 * np.pi * radius**3
    m_cyl = mass * v_cyl / (v_cyl + v_caps)
    m_hemi = 0.5 * (mass - m_cyl)
    axial = 0.5 * m_cyl * radius**2 + 2 * 0.4 * m_hemi * radius**2
    offset = 0.5 * length + 3.0 * radius / 8.0
    across = m_cyl * (radius**2 / 4 + length**2 / 12) + 2 * m_hemi * (83 / 320 * radius**2 + offset**2)
    return float(axial), float(across)


def _pair(name: str, value, positive: bool = True) -> tuple[float, float]:
    try:
        pair = tuple(float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{name} must be two numbers, got {value!r}") from exc
    if len(pair) != 2 or not all(np.isfinite(pair)) or (positive and min(pair) <= 0):
        raise ConfigError(f"{name} must be two finite numbers{' > 0' if positive else ''}, got {value!r}")
    return pair


@dataclass(frozen=True)
class ArmConfig:
    """Physical parameters of the arm (SI units). ``link_masses=None`` derives them from density."""

    variant: str = "vertical"
    link_lengths: tuple[float, float] = (0.30, 0.25)  # m
    link_radii: tuple[float, float] = (0.025, 0.02)  # m, capsule radii
    link_density: float = 1800.0  # kg/m^3 (glass/carbon composite), if link_masses is None
    link_masses: tuple[float, float] | None = None  # kg
    joint_damping: tuple[float, float] = (0.05, 0.05)  # N m s / rad
    torque_limits: tuple[float, float] = (8.0, 3.0)  # N m, symmetric ctrlrange
    joint_ranges: tuple[tuple[float, float], tuple[float, float]] = ((-3.0, 3.0), (0.05, 2.9))  # rad
    timestep: float = 0.002  # s, physics step

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ConfigError(f"variant must be one of {list(VARIANTS)}, got {self.variant!r}")
        for name in ("link_lengths", "link_radii", "torque_limits"):
            object.__setattr__(self, name, _pair(name, getattr(self, name)))
        if self.link_masses is not None:
            object.__setattr__(self, "link_masses", _pair("link_masses", self.link_masses))
        damping = _pair("joint_damping", self.joint_damping, positive=False)
        if min(damping) < 0:
            raise ConfigError(f"joint_damping must be >= 0, got {self.joint_damping!r}")
        object.__setattr__(self, "joint_damping", damping)
        ranges = tuple(_pair("joint_ranges entry", r, positive=False) for r in self.joint_ranges)
        if len(ranges) != 2 or any(lo >= hi for lo, hi in ranges):
            raise ConfigError(f"joint_ranges must be two (lo, hi) pairs with lo < hi, got {self.joint_ranges!r}")
        object.__setattr__(self, "joint_ranges", ranges)
        for name in ("link_density", "timestep"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be finite and > 0, got {value!r}")
        if any(2 * r >= length for r, length in zip(self.link_radii, self.link_lengths)):
            raise ConfigError(f"link radii {self.link_radii} must be < half the link lengths {self.link_lengths}")

    @property
    def masses(self) -> tuple[float, float]:
        """Link masses (kg): ``link_masses`` or density x capsule volume."""
        if self.link_masses is not None:
            return self.link_masses
        return tuple(capsule_mass(r, L, self.link_density) for r, L in zip(self.link_radii, self.link_lengths))

    def kinematics(self) -> TwoLinkKinematics:
        """Pure-numpy kinematics with this arm's link lengths (elbow branch q2 > 0)."""
        return TwoLinkKinematics(*self.link_lengths, elbow_sign=1)

    def as_dict(self) -> dict:
        """JSON-serialisable description (for file metadata)."""
        return {
            "variant": self.variant,
            "link_lengths": list(self.link_lengths),
            "link_radii": list(self.link_radii),
            "link_masses": list(self.masses),
            "joint_damping": list(self.joint_damping),
            "torque_limits": list(self.torque_limits),
            "joint_ranges": [list(r) for r in self.joint_ranges],
            "timestep": self.timestep,
        }


def build_mjcf(config: ArmConfig) -> mjcf.RootElement:
    """The scene of ``config.variant`` as a dm_control MJCF tree with ``config`` applied."""
    root = mjcf.from_path(str(MODEL_DIR / SCENE_FILES[config.variant]))
    root.option.timestep = config.timestep
    for i, body_name in enumerate(LINK_BODIES):
        length = config.link_lengths[i]
        geom = root.find("geom", body_name)
        geom.fromto = [0, 0, 0, length, 0, 0]
        geom.size = [config.link_radii[i]]
        geom.mass = config.masses[i]
        joint = root.find("joint", JOINT_NAMES[i])
        joint.damping = config.joint_damping[i]
        joint.range = list(config.joint_ranges[i])
        limit = config.torque_limits[i]
        root.find("actuator", JOINT_NAMES[i]).ctrlrange = [-limit, limit]
    root.find("body", "forearm").pos = [config.link_lengths[0], 0, 0]
    root.find("site", EE_SITE).pos = [config.link_lengths[1], 0, 0]
    return root


def build_xml(config: ArmConfig) -> str:
    """The exact MJCF XML string for ``config`` (compiled as-is and attached to recordings)."""
    return build_mjcf(config).to_xml_string()


def check_warnings(data: mujoco.MjData, context: str) -> None:
    """Raise SimulationError if MuJoCo raised any warning (NaN/unstable state, bad controls...)."""
    counts = data.warning.number  # (mjNWARNING,) array; iterating the struct list is ~50x slower
    if counts.any():
        hit = {mujoco.mjtWarning(i).name: int(n) for i, n in enumerate(counts) if n}
        raise SimulationError(f"MuJoCo warnings during {context}: {hit} (time {data.time:.3f} s)")
