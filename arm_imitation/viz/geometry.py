"""Static Rerun geometry of an MJCF model: one archetype per (body, primitive kind).

The MJCF is compiled with MuJoCo and its geoms are read back in each body's frame, so what the
viewer draws is exactly what was simulated. Supported primitives: capsule, cylinder, box, sphere,
ellipsoid. Planes, meshes and height fields are skipped (listed in :attr:`BodyGeometry.skipped`).

Frames: every archetype is expressed in its body's frame; the rollout logs the body's world pose
(``xpos``, ``xquat``) as a ``Transform3D`` on the body entity. Rerun quaternions are (x, y, z, w),
MuJoCo's are (w, x, y, z).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
import rerun as rr

from arm_imitation.errors import ConfigError

_SKIPPED = {
    int(mujoco.mjtGeom.mjGEOM_PLANE): "plane",
    int(mujoco.mjtGeom.mjGEOM_HFIELD): "hfield",
    int(mujoco.mjtGeom.mjGEOM_MESH): "mesh",
}
_SOLID = rr.components.FillMode.Solid
KINDS = ("capsules", "cylinders", "boxes", "ellipsoids")
_KIND_OF = {
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsules",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinders",
    int(mujoco.mjtGeom.mjGEOM_BOX): "boxes",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "ellipsoids",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoids",
}


def wxyz_to_xyzw(quat: np.ndarray) -> np.ndarray:
    """(..., 4) MuJoCo (w, x, y, z) quaternions -> Rerun (x, y, z, w), same rotation."""
    quat = np.asarray(quat, dtype=np.float64)
    return np.concatenate([quat[..., 1:], quat[..., :1]], axis=-1)


def quat_rotate(quat_wxyz: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """Rotate (3,) ``vec`` by the unit (w, x, y, z) quaternion ``quat_wxyz``; returns (3,)."""
    w, xyz = float(quat_wxyz[0]), np.asarray(quat_wxyz[1:], dtype=np.float64)
    vec = np.asarray(vec, dtype=np.float64)
    return vec + 2.0 * np.cross(xyz, np.cross(xyz, vec) + w * vec)


@dataclass
class GeomPrimitive:
    """One geom in its body frame: kind, body index, centre (3,) m, quat (4,) wxyz, size (3,) m, rgba (4,) 0..1."""

    kind: str
    name: str
    body: int
    pos: np.ndarray
    quat: np.ndarray
    size: np.ndarray
    rgba: np.ndarray


@dataclass
class BodyGeometry:
    """Drawable geoms of a model by body index; ``up``: world axis against gravity ("y" or "z", for the
    viewer's camera); ``welded``: fixed world poses of bodies without DOF (their Transform3D is
    logged once, static); ``skipped`` names unsupported geoms."""

    body_names: tuple[str, ...]
    up: str = "z"
    welded: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    primitives: list[GeomPrimitive] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)

    def of_body(self, body: int, kind: str) -> list[GeomPrimitive]:
        """Primitives of ``kind`` (one of KINDS) attached to body index ``body``."""
        return [p for p in self.primitives if p.body == body and p.kind == kind]


def _geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    mat = int(model.geom_matid[g])
    return np.array(model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g], dtype=np.float64)


def read_geometry(model: mujoco.MjModel) -> BodyGeometry:
    """Read every geom of a compiled model into body-frame primitives."""
    names = tuple(model.body(i).name or f"body_{i}" for i in range(model.nbody))
    g = model.opt.gravity
    up = "y" if abs(g[1]) > abs(g[2]) and abs(g[1]) > abs(g[0]) else "z"  # "up" = against gravity
    geometry = BodyGeometry(body_names=names, up=up, welded=welded_poses(model))
    for g in range(model.ngeom):
        gtype, name = int(model.geom_type[g]), model.geom(g).name or f"geom_{g}"
        if gtype not in _KIND_OF:
            geometry.skipped.append(f"{name} ({_SKIPPED.get(gtype, gtype)})")
            continue
        geometry.primitives.append(
            GeomPrimitive(
                kind=_KIND_OF[gtype],
                name=name,
                body=int(model.geom_bodyid[g]),
                pos=model.geom_pos[g].copy(),
                quat=model.geom_quat[g].copy(),
                size=model.geom_size[g].copy(),
                rgba=_geom_rgba(model, g),
            )
        )
    return geometry


def geometry_from_xml(model_xml: str) -> BodyGeometry:
    """Compile MJCF ``model_xml`` with MuJoCo and read its geoms (see :func:`read_geometry`)."""
    return read_geometry(mujoco.MjModel.from_xml_string(model_xml))


def capsule_start(prim: GeomPrimitive) -> np.ndarray:
    """(3,) body-frame centre of a capsule's first end cap (MuJoCo: centre - half-length along local z)."""
    return prim.pos - quat_rotate(prim.quat, np.array([0.0, 0.0, prim.size[1]]))


def archetype(kind: str, prims: list[GeomPrimitive]):
    """The Rerun archetype drawing ``prims`` (all of ``kind``) in their body frame."""
    colors = np.array([np.clip(p.rgba, 0, 1) * 255 for p in prims], dtype=np.uint8)
    quats = wxyz_to_xyzw(np.array([p.quat for p in prims]))
    labels = [p.name for p in prims]
    if kind == "capsules":
        return rr.Capsules3D(
            lengths=[2 * p.size[1] for p in prims],
            radii=[p.size[0] for p in prims],
            translations=[capsule_start(p) for p in prims],
            quaternions=quats,
            colors=colors,
            labels=labels,
        )
    if kind == "cylinders":
        return rr.Cylinders3D(
            lengths=[2 * p.size[1] for p in prims],
            radii=[p.size[0] for p in prims],
            centers=[p.pos for p in prims],
            quaternions=quats,
            colors=colors,
            labels=labels,
        )
    if kind == "boxes":
        return rr.Boxes3D(
            half_sizes=[p.size for p in prims],
            centers=[p.pos for p in prims],
            quaternions=quats,
            colors=colors,
            labels=labels,
            fill_mode=_SOLID,
        )
    if kind == "ellipsoids":
        sizes = [p.size if p.size[1] > 0 else np.full(3, p.size[0]) for p in prims]  # sphere: size[0] only
        return rr.Ellipsoids3D(
            half_sizes=sizes,
            centers=[p.pos for p in prims],
            quaternions=quats,
            colors=colors,
            labels=labels,
            fill_mode=_SOLID,
        )
    raise ConfigError(f"unknown geometry kind {kind!r}; valid: {list(KINDS)}")


def static_archetypes(geometry: BodyGeometry, entity_names: list[str]) -> list[tuple[str, object]]:
    """(sub-path ``<body>/<kind>``, archetype) for every body with geoms: build once, log per rollout."""
    out = []
    for body in range(len(geometry.body_names)):
        for kind in KINDS:
            prims = geometry.of_body(body, kind)
            if prims:
                out.append((f"{entity_names[body]}/{kind}", archetype(kind, prims)))
    return out


def welded_poses(model: mujoco.MjModel) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """World pose (pos (3,) m, quat (4,) wxyz) of every non-world body welded to the world (no DOF)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    return {
        i: (data.xpos[i].copy(), data.xquat[i].copy()) for i in range(1, model.nbody) if int(model.body_weldid[i]) == 0
    }
