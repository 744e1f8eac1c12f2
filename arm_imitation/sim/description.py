"""The arm as ROS tools describe a robot: a URDF of the compiled MJCF and its TF frames over time.

``urdf(model)`` writes one URDF link per MuJoCo body below the world (capsules as a cylinder plus
two spheres, cylinders, boxes, spheres; colours from the materials), one revolute joint per hinge
(axis, range, torque limit of its motor) and a fixed joint to the end-effector frame. ``frames``
gives, for joint angles q (T, 2), every parent → child transform of that tree, computed with
MuJoCo's own kinematics, so a viewer that animates the URDF from these frames draws exactly the
simulated arm. Frame names are the body names, ``world`` and ``end_effector``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np

from arm_imitation.sim.arm import EE_SITE

WORLD_FRAME = "world"
_VELOCITY_LIMIT = 100.0  # rad/s, URDF requires one; the MJCF sets none


@dataclass(frozen=True)
class FrameTree:
    """Parent → child transforms: ``static`` [(parent, child, translation (3,), quat (4,) x y z w)],
    ``moving`` [(parent, child)] with ``translation`` (T, K, 3) and ``rotation`` (T, K, 4) x y z w;
    ``ee_rotation`` (T, 4) x y z w: the end-effector frame's orientation in the world."""

    static: list[tuple[str, str, np.ndarray, np.ndarray]]
    moving: list[tuple[str, str]]
    translation: np.ndarray
    rotation: np.ndarray
    ee_rotation: np.ndarray


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    return np.concatenate([wxyz[..., 1:], wxyz[..., :1]], axis=-1)


def _relative(parent_pos, parent_quat, child_pos, child_quat) -> tuple[np.ndarray, np.ndarray]:
    """Child pose (translation (3,), quat (4,) w x y z) in the parent's frame."""
    inv = np.zeros(4)
    mujoco.mju_negQuat(inv, parent_quat)
    t, q = np.zeros(3), np.zeros(4)
    mujoco.mju_rotVecQuat(t, child_pos - parent_pos, inv)
    mujoco.mju_mulQuat(q, inv, child_quat)
    return t, q


def _body_name(model: mujoco.MjModel, b: int) -> str:
    return WORLD_FRAME if b == 0 else model.body(b).name


def frames(model: mujoco.MjModel, q: np.ndarray) -> FrameTree:
    """Every transform of the URDF's tree at joint angles ``q`` (T, nq) rad (see the module docstring)."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    data = mujoco.MjData(model)
    site = model.site(EE_SITE) if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, EE_SITE) >= 0 else None
    pairs = [(int(model.body_parentid[b]), b) for b in range(1, model.nbody)]
    moving = [(p, b) for p, b in pairs if model.body_jntnum[b] > 0]
    static = [(p, b) for p, b in pairs if model.body_jntnum[b] == 0]
    mujoco.mj_kinematics(model, data)
    out_static = []
    for p, b in static:
        t, r = _relative(data.xpos[p], data.xquat[p], data.xpos[b], data.xquat[b])
        out_static.append((_body_name(model, p), _body_name(model, b), t, _xyzw(r)))
    if site is not None:
        ee_parent, ee_quat = int(site.bodyid[0]), site.quat.copy()
        out_static.append((_body_name(model, ee_parent), EE_SITE, site.pos.copy(), _xyzw(ee_quat)))
    else:  # no end-effector frame: its orientation is the world's
        ee_parent, ee_quat = 0, np.array([1.0, 0.0, 0.0, 0.0])
    trans, rot = np.empty((len(q), len(moving), 3)), np.empty((len(q), len(moving), 4))
    ee_rot = np.empty((len(q), 4))
    for k, qk in enumerate(q):
        data.qpos[:] = qk
        mujoco.mj_kinematics(model, data)
        for j, (p, b) in enumerate(moving):
            t, r = _relative(data.xpos[p], data.xquat[p], data.xpos[b], data.xquat[b])
            trans[k, j], rot[k, j] = t, _xyzw(r)
        mujoco.mju_mulQuat(ee_rot[k], data.xquat[ee_parent], ee_quat)
    names = [(_body_name(model, p), _body_name(model, b)) for p, b in moving]
    return FrameTree(out_static, names, trans, rot, _xyzw(ee_rot))


def _rpy(wxyz: np.ndarray) -> np.ndarray:
    """URDF roll, pitch, yaw (fixed axes x, y, z) of a w x y z quaternion."""
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(wxyz, dtype=np.float64))
    m = m.reshape(3, 3)
    pitch = np.arcsin(-np.clip(m[2, 0], -1.0, 1.0))
    return np.array([np.arctan2(m[2, 1], m[2, 2]), pitch, np.arctan2(m[1, 0], m[0, 0])])


def _numbers(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _origin(parent: ET.Element, pos, wxyz) -> None:
    ET.SubElement(parent, "origin", xyz=_numbers(pos), rpy=_numbers(_rpy(wxyz)))


def _visuals(link: ET.Element, model: mujoco.MjModel, g: int) -> None:
    """URDF visual(s) of geom ``g``: capsule = cylinder + two spheres; cylinder, box, sphere as they are."""
    kind, size, pos, quat = int(model.geom_type[g]), model.geom_size[g], model.geom_pos[g], model.geom_quat[g]
    mat = int(model.geom_matid[g])
    rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
    shapes = []
    if kind in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
        shapes.append(("cylinder", {"radius": repr(float(size[0])), "length": repr(float(2 * size[1]))}, pos))
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        axis = np.zeros(3)
        mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, size[1]]), quat)
        shapes += [("sphere", {"radius": repr(float(size[0]))}, pos + s * axis) for s in (-1.0, 1.0)]
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        shapes.append(("box", {"size": _numbers(2 * size)}, pos))
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        shapes.append(("sphere", {"radius": repr(float(size[0]))}, pos))
    for i, (tag, attrs, centre) in enumerate(shapes):
        visual = ET.SubElement(link, "visual", name=f"{model.geom(g).name or f'geom_{g}'}_{i}")
        _origin(visual, centre, quat)
        ET.SubElement(ET.SubElement(visual, "geometry"), tag, attrs)
        material = ET.SubElement(visual, "material", name=f"{link.get('name')}_{g}_{i}")
        ET.SubElement(material, "color", rgba=" ".join(f"{float(c):.4g}" for c in rgba))


def _joint(robot: ET.Element, model: mujoco.MjModel, b: int, motors: dict[int, int]) -> None:
    """The URDF joint from body ``b``'s parent to ``b``: revolute for a hinge, else fixed."""
    hinges = [j for j in range(model.njnt) if model.jnt_bodyid[j] == b]
    joint = ET.SubElement(robot, "joint", name=model.joint(hinges[0]).name if hinges else f"{model.body(b).name}_fixed")
    joint.set("type", "revolute" if hinges else "fixed")
    ET.SubElement(joint, "parent", link=model.body(int(model.body_parentid[b])).name)
    ET.SubElement(joint, "child", link=model.body(b).name)
    _origin(joint, model.body_pos[b], model.body_quat[b])
    if hinges:
        j = hinges[0]
        ET.SubElement(joint, "axis", xyz=_numbers(model.jnt_axis[j]))
        effort = abs(float(model.actuator_ctrlrange[motors[j], 1])) if j in motors else 0.0
        limit = {"lower": model.jnt_range[j, 0], "upper": model.jnt_range[j, 1], "effort": effort}
        ET.SubElement(joint, "limit", {k: repr(float(v)) for k, v in {**limit, "velocity": _VELOCITY_LIMIT}.items()})


def urdf(model: mujoco.MjModel, name: str = "two_link_arm") -> str:
    """URDF text of ``model`` (see the module docstring); its root link is the world's child body."""
    robot = ET.Element("robot", name=name)
    for b in range(1, model.nbody):
        link = ET.SubElement(robot, "link", name=model.body(b).name)
        for g in np.flatnonzero(model.geom_bodyid == b):
            _visuals(link, model, int(g))
    motors = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)}
    for b in range(2, model.nbody):
        _joint(robot, model, b, motors)
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, EE_SITE) >= 0:
        site = model.site(EE_SITE)
        ET.SubElement(robot, "link", name=EE_SITE)
        fixed = ET.SubElement(robot, "joint", name=f"{EE_SITE}_fixed", type="fixed")
        ET.SubElement(fixed, "parent", link=model.body(int(site.bodyid[0])).name)
        ET.SubElement(fixed, "child", link=EE_SITE)
        _origin(fixed, site.pos, site.quat)
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
