"""The MuJoCo two-link arm's description: a validated :class:`ArmConfig` turned into MJCF XML.

The MJCF files in ``models/two_link_arm/`` are the source of truth (menagerie style). ``build_xml``
reads the scene of the chosen gravity variant with the standard library's XML parser, inlines its
``<include>`` (MuJoCo's own rule: the included file's top-level elements take the include's place),
rewrites link lengths, radii, masses, damping, joint ranges, torque limits and timestep from the
config through named element lookups, and serialises the result; the returned string is exactly
what gets compiled and attached to every recorded file. Numbers are written with ``repr`` (the
shortest text that parses back to the same float64), so the compiled model carries the config's
values bit for bit. (``mujoco.MjSpec`` edits the same tree faster still, but its XML writer keeps 6
significant digits, so its text would not recompile to the same model: ``tools/bench_build_mjcf.py``.)

Variants: ``"vertical"`` (scene.xml, gravity (0, -9.81, 0) in the arm plane, the default) and
``"table"`` (scene_table.xml, gravity (0, 0, -9.81) perpendicular to the arm plane).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from arm_imitation.errors import ConfigError, SimulationError
from arm_imitation.task.kinematics import TwoLinkKinematics

if TYPE_CHECKING:
    import mujoco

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


def _numbers(*values: float) -> str:
    """MJCF number list: each float64 as its shortest exact text (``repr``)."""
    return " ".join(repr(float(v)) for v in values)


def _inline_includes(root: ET.Element, folder: Path) -> None:
    """Merge every top-level ``<include file=...>`` of ``root`` into it: each section of the included
    file joins the scene's section of the same name (the scene's own entries first, then the
    included ones; attributes of both), else is appended. MuJoCo compiles the result like the
    include itself, with the element order (hence ids) of earlier recordings."""
    for include in root.findall("./include"):
        included = ET.parse(folder / include.get("file", "")).getroot()
        _inline_includes(included, folder)
        root.remove(include)
        for section in included:
            host = root.find(f"./{section.tag}")
            if host is None:
                root.append(section)
                continue
            for key, value in section.attrib.items():
                host.attrib.setdefault(key, value)
            host.extend(list(section))


def _named(root: ET.Element, tag: str, name: str) -> ET.Element:
    """The element ``<tag name=name>`` anywhere below ``root`` (``tag`` "*": any; ConfigError if absent)."""
    found = root.find(f".//{tag}[@name='{name}']")
    if found is None:
        raise ConfigError(f"the arm's MJCF has no <{tag} name={name!r}> (model folder {MODEL_DIR})")
    return found


def build_tree(config: ArmConfig) -> ET.Element:
    """The scene of ``config.variant`` as one XML tree (includes inlined) with ``config`` applied."""
    root = ET.parse(MODEL_DIR / SCENE_FILES[config.variant]).getroot()
    _inline_includes(root, MODEL_DIR)
    _named_option(root).set("timestep", _numbers(config.timestep))
    for i, body_name in enumerate(LINK_BODIES):
        geom = _named(root, "geom", body_name)
        geom.set("fromto", _numbers(0, 0, 0, config.link_lengths[i], 0, 0))
        geom.set("size", _numbers(config.link_radii[i]))
        geom.set("mass", _numbers(config.masses[i]))
        joint = _named(root, "joint", JOINT_NAMES[i])
        joint.set("damping", _numbers(config.joint_damping[i]))
        joint.set("range", _numbers(*config.joint_ranges[i]))
        limit = config.torque_limits[i]
        actuator = root.find(f"./actuator/*[@name='{JOINT_NAMES[i]}']")
        if actuator is None:
            raise ConfigError(f"the arm's MJCF has no actuator {JOINT_NAMES[i]!r}")
        actuator.set("ctrlrange", _numbers(-limit, limit))
    _named(root, "body", "forearm").set("pos", _numbers(config.link_lengths[0], 0, 0))
    _named(root, "site", EE_SITE).set("pos", _numbers(config.link_lengths[1], 0, 0))
    return root


def _named_option(root: ET.Element) -> ET.Element:
    """The top-level ``<option>`` (one after :func:`_inline_includes`)."""
    option = root.find("./option")
    if option is None:
        raise ConfigError("the arm's MJCF has no <option> element")
    return option


def build_xml(config: ArmConfig) -> str:
    """The exact MJCF XML string for ``config`` (compiled as-is and attached to recordings)."""
    return ET.tostring(build_tree(config), encoding="unicode")


def check_warnings(data: mujoco.MjData, context: str) -> None:
    """Raise SimulationError if MuJoCo raised any warning (NaN/unstable state, bad controls...)."""
    import mujoco  # here: describing the arm (and listing its variants) needs no simulator

    counts = data.warning.number  # (mjNWARNING,) array; iterating the struct list is ~50x slower
    if counts.any():
        hit = {mujoco.mjtWarning(i).name: int(n) for i, n in enumerate(counts) if n}
        raise SimulationError(f"MuJoCo warnings during {context}: {hit} (time {data.time:.3f} s)")
