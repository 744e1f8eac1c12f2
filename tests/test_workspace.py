"""LASA -> workspace map and reachability checks, on the real LASA data."""

import numpy as np
import pytest

from arm_imitation.errors import ConfigError, UnreachableMappingError
from arm_imitation.task.kinematics import TwoLinkKinematics
from arm_imitation.task.lasa import SHAPES, load_shape
from arm_imitation.task.workspace import ReachabilityLimits, WorkspaceMap, check_reachable, safe_annulus

KIN = TwoLinkKinematics(0.30, 0.25)


def test_map_round_trip_and_rates():
    wmap = WorkspaceMap(goal=(0.31, 0.12), scale=0.004)
    p = np.random.default_rng(0).normal(0, 30, (100, 2))
    m = wmap.to_workspace(p)
    np.testing.assert_allclose(m, np.array([0.31, 0.12]) + 0.004 * p, rtol=0, atol=1e-15)
    np.testing.assert_allclose(wmap.to_lasa(m), p, atol=1e-10)
    np.testing.assert_allclose(wmap.to_workspace_rate(p), 0.004 * p)
    np.testing.assert_array_equal(wmap.to_workspace(np.zeros(2)), [0.31, 0.12])


def test_default_map_accepts_every_shape_far_from_singularities():
    wmap, limits = WorkspaceMap(), ReachabilityLimits(0.3, ((-3.0, 3.0), (0.05, 2.9)))
    lo, hi = np.inf, -np.inf
    for shape in SHAPES:
        for k, demo in enumerate(load_shape(shape).demos):
            q = check_reachable(wmap.to_workspace(demo.pos), KIN, limits, wmap, f"{shape} {k}")
            lo, hi = min(lo, q[:, 1].min()), max(hi, q[:, 1].max())
    assert 0.3 < lo and hi < np.pi - 0.3


def test_too_large_scale_names_the_first_sample_outside_the_annulus():
    wmap = WorkspaceMap(scale=0.02)
    pos = load_shape("Angle").demos[0].pos
    m = wmap.to_workspace(pos)
    first = int(np.flatnonzero(np.linalg.norm(m, axis=1) > 0.55)[0])
    with pytest.raises(UnreachableMappingError, match=rf"sample {first} of Angle demo 0 .*LASA.*annulus"):
        check_reachable(m, KIN, ReachabilityLimits(), wmap, "Angle demo 0")


def test_singularity_margin_is_enforced():
    inner, outer = safe_annulus(KIN, 0.3)
    ok = np.array([[inner + 1e-6, 0.0], [0.0, outer - 1e-6]])
    check_reachable(ok, KIN, ReachabilityLimits(0.3))
    with pytest.raises(UnreachableMappingError, match="sample 1 .*singularity margin"):
        check_reachable(np.array([[0.3, 0.1], [outer + 1e-4, 0.0]]), KIN, ReachabilityLimits(0.3))
    with pytest.raises(UnreachableMappingError, match="sample 0 .*singularity margin"):
        check_reachable(np.array([[inner - 1e-4, 0.0]]), KIN, ReachabilityLimits(0.3))
    # margin 0 accepts the whole annulus
    check_reachable(np.array([[0.5499, 0.0], [0.0501, 0.0]]), KIN, ReachabilityLimits(0.0))


def test_joint_range_check():
    p = np.array([[0.3, 0.15], [-0.3, -0.05]])  # second point needs |q1| near pi
    limits = ReachabilityLimits(0.3, ((-2.0, 2.0), (0.05, 2.9)))
    with pytest.raises(UnreachableMappingError, match="sample 1 .*joint 0"):
        check_reachable(p, KIN, limits)


@pytest.mark.parametrize("kwargs", [{"scale": 0.0}, {"scale": -1.0}, {"goal": (0.3,)}, {"goal": (np.nan, 0.1)}])
def test_bad_map(kwargs):
    with pytest.raises(ConfigError):
        WorkspaceMap(**kwargs)


@pytest.mark.parametrize(
    "kwargs", [{"singularity_margin": -0.1}, {"singularity_margin": 2.0}, {"joint_ranges": ((1.0, -1.0), (0.0, 1.0))}]
)
def test_bad_limits(kwargs):
    with pytest.raises(ConfigError):
        ReachabilityLimits(**kwargs)


def test_the_earliest_sample_is_named_whatever_the_reason():
    inner, outer = safe_annulus(KIN, 0.3)
    p = np.array([[0.3, 0.15], [outer + 1e-4, 0.0], [0.7, 0.0]])  # 1: near-singular, 2: unreachable
    with pytest.raises(UnreachableMappingError, match="sample 1 .*singularity"):
        check_reachable(p, KIN, ReachabilityLimits(0.3))
    with pytest.raises(UnreachableMappingError, match="sample 2 .*annulus"):
        check_reachable(p, KIN, ReachabilityLimits(0.0))
