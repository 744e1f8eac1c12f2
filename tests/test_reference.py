"""Re-timed references: exact endpoints at rest, analytic derivatives, path geometry preserved."""

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from arm_imitation.errors import ConfigError
from arm_imitation.task.kinematics import TwoLinkKinematics
from arm_imitation.task.lasa import SHAPES, load_shape
from arm_imitation.task.reference import (
    ReferenceConfig,
    RetimedPath,
    control_times,
    hold_reference,
    sample_path,
    smootherstep,
)
from arm_imitation.task.workspace import WorkspaceMap

KIN = TwoLinkKinematics(0.30, 0.25)
WMAP = WorkspaceMap()


def _path(shape="Sshape", k=0, ramp=0.5):
    demo = load_shape(shape).demos[k]
    return demo, RetimedPath(demo.t, WMAP.to_workspace(demo.pos), ramp)


def test_smootherstep_values_and_derivatives():
    x = np.linspace(0, 1, 10001)
    integral, s, ds = smootherstep(x)
    assert (s[0], s[-1], ds[0], ds[-1], integral[0]) == (0, 1, 0, 0, 0)
    assert integral[-1] == pytest.approx(0.5, abs=1e-15)
    h = x[1] - x[0]
    np.testing.assert_allclose(np.gradient(integral, h)[1:-1], s[1:-1], atol=1e-7)
    np.testing.assert_allclose(np.gradient(s, h)[1:-1], ds[1:-1], atol=1e-6)


@pytest.mark.parametrize("shape", SHAPES)
def test_reference_starts_and_ends_at_rest_on_the_lasa_endpoints(shape):
    demo, path = _path(shape)
    assert path.duration == pytest.approx(demo.t[-1] + 0.5)
    y, yd, ydd = path.evaluate(np.array([0.0, path.duration, path.duration + 3.0]))
    np.testing.assert_array_equal(y[0], WMAP.to_workspace(demo.pos[0]))
    np.testing.assert_allclose(y[1:], np.tile(WMAP.goal, (2, 1)), atol=1e-15)
    np.testing.assert_allclose(yd, 0.0, atol=1e-15)
    np.testing.assert_allclose(ydd, 0.0, atol=1e-15)


def test_derivatives_are_exact_and_continuous():
    _, path = _path("Angle")
    t = np.linspace(0, path.duration, 200001)
    y, yd, ydd = path.evaluate(t)
    h = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(y, h, axis=0)[1:-1], yd[1:-1], atol=2e-5)
    # acceleration jumps at most a little between 5 us neighbours: no impulse anywhere, incl. the ends
    assert np.abs(np.diff(ydd, axis=0)).max() < 0.01
    end = t > path.duration - path.ramp_time
    assert np.abs(ydd[end]).max() < 1.0  # m/s^2; a one-sample stop would need ~ 10 m/s^2


def test_middle_section_follows_the_lasa_timing_and_samples():
    demo, path = _path("Sshape")
    mid = (demo.t > 0.5) & (demo.t < demo.t[-1] - 0.5)
    y, yd, _ = path.evaluate(demo.t[mid] + 0.25)  # ramp of 0.5 s covers 0.25 s of path time
    np.testing.assert_allclose(y, WMAP.to_workspace(demo.pos[mid]), atol=1e-12)
    spline = CubicSpline(demo.t, WMAP.to_workspace(demo.pos))
    np.testing.assert_allclose(yd, spline(demo.t[mid], 1), atol=1e-12)


def test_warp_is_monotone_so_the_geometry_is_kept():
    _, path = _path("heee")
    sigma, rate, _ = path.warp(np.linspace(0, path.duration, 5001))
    assert np.all(np.diff(sigma) >= 0) and np.all(rate >= 0)
    assert sigma[0] == 0 and sigma[-1] == pytest.approx(path.path_time, abs=1e-12)


def test_sampled_joint_reference_is_consistent():
    _, path = _path("Worm")
    ref = sample_path(path, KIN, 0.05, 1.0)
    np.testing.assert_allclose(ref.t, np.arange(len(ref)) * 0.05, rtol=0, atol=0)
    assert ref.t[-2] >= path.duration + 1.0 - 1e-9 and ref.t[-3] < path.duration + 1.0
    np.testing.assert_allclose(KIN.fk(ref.q), ref.y, atol=1e-12)
    np.testing.assert_allclose(KIN.task_velocity(ref.q, ref.qd), ref.yd, atol=1e-12)
    # qdd through Jdot vs differentiated qd, on a smooth synthetic path (a LASA spline's third
    # derivative jumps at every sample, which spoils finite differences of its second)
    t = np.linspace(0.0, 3.0, 301)
    smooth = RetimedPath(t, np.stack([0.3 + 0.08 * np.sin(t), 0.15 + 0.06 * np.cos(2 * t)], axis=1), 0.5)
    fine = sample_path(smooth, KIN, 0.0005, 0.0)
    np.testing.assert_allclose(np.gradient(fine.qd, 0.0005, axis=0)[1:-1], fine.qdd[1:-1], atol=1e-4)


def test_hold_reference_is_constant_at_the_goal():
    ref = hold_reference(np.array(WMAP.goal), KIN, 0.05, 2.0)
    assert len(ref) == 42
    np.testing.assert_allclose(ref.y, np.tile(WMAP.goal, (42, 1)))
    assert np.all(ref.qd == 0) and np.all(ref.qdd == 0)
    np.testing.assert_allclose(ref.q, np.tile(KIN.ik(np.array(WMAP.goal)), (42, 1)))


def test_bad_inputs():
    demo = load_shape("Line").demos[0]
    with pytest.raises(ConfigError, match="ramp_time"):
        RetimedPath(demo.t, demo.pos, ramp_time=100.0)
    with pytest.raises(ConfigError, match="increasing"):
        RetimedPath(demo.t[::-1], demo.pos)
    with pytest.raises(ConfigError):
        RetimedPath(demo.t, demo.pos[:, :1])
    with pytest.raises(ConfigError):
        control_times(1.0, 0.0)
    with pytest.raises(ConfigError):
        ReferenceConfig(ramp_time=0.0)
    with pytest.raises(ConfigError):
        ReferenceConfig(settle_time=-1.0)
