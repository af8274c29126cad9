"""Random initial states: the Haar distribution restricted to a ball, and uniform-angle sampling.

Haar-distributed rotations have angle density (1 - cos t)/pi on [0, pi]; restricted to angles up
to a, the CDF is (t - sin t)/(a - sin a). The Kolmogorov-Smirnov statistic of 20,000 samples has
a 1 % critical value of 1.63/sqrt(N) = 0.0115; with a fixed seed these tests are deterministic,
and uniform-angle samples (the wrong distribution) are far outside it.
"""

import numpy as np
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

from lcons.groups import SO3, Rn
from lcons.sampling import haar_angles, random_rotations, random_states, random_states_batch

N = 20_000
KS_1_PERCENT = 1.63 / np.sqrt(N)


def angles_of(R):
    return np.linalg.norm(SO3.log(R), axis=-1)


@pytest.mark.parametrize("max_deg", [10.0, 90.0, 180.0])
def test_haar_angles_follow_the_restricted_cdf(max_deg):
    a = np.deg2rad(max_deg)
    t = angles_of(random_rotations(np.random.default_rng(1), N, a, "haar"))
    assert t.max() <= a + 1e-12
    ks = stats.kstest(t, lambda x: (x - np.sin(x)) / (a - np.sin(a)))
    assert ks.statistic < KS_1_PERCENT, ks
    wrong = stats.kstest(angles_of(random_rotations(np.random.default_rng(1), N, a, "uniform_angle")),
                         lambda x: (x - np.sin(x)) / (a - np.sin(a)))
    assert wrong.statistic > 5 * KS_1_PERCENT  # the test can tell the distributions apart


def test_haar_on_the_whole_group_matches_scipy():
    ours = angles_of(random_rotations(np.random.default_rng(2), N, np.pi, "haar"))
    scipy_haar = Rotation.random(N, random_state=3).magnitude()
    assert stats.ks_2samp(ours, scipy_haar).statistic < 1.36 * np.sqrt(2 / N) * 1.2  # 5 % two-sample bound, 20 % slack
    # axes are uniform: the mean rotation vector direction vanishes
    axes = SO3.log(random_rotations(np.random.default_rng(4), N, np.pi / 2, "haar"))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    assert np.all(np.abs(axes.mean(axis=0)) < 4 / np.sqrt(N))


def test_haar_angles_invert_the_cdf_exactly():
    a = 2.0
    t = haar_angles(np.random.default_rng(5), 1000, a)
    u = (t - np.sin(t)) / (a - np.sin(a))
    again = haar_angles(np.random.default_rng(5), 1000, a)
    np.testing.assert_array_equal(t, again)
    rng = np.random.default_rng(5)
    np.testing.assert_allclose(u, rng.uniform(0, 1, 1000), atol=1e-15)
    assert haar_angles(np.random.default_rng(0), 3, 0.0).tolist() == [0.0, 0.0, 0.0]
    with pytest.raises(ValueError):
        haar_angles(np.random.default_rng(0), 3, 4.0)


def test_random_states_are_reproducible_and_bounded():
    g1, v1 = random_states(SO3, 100, 11, max_angle_deg=45, max_omega_deg_s=3, distribution="haar")
    g2, v2 = random_states(SO3, 100, 11, max_angle_deg=45, max_omega_deg_s=3, distribution="haar")
    np.testing.assert_array_equal(g1, g2)
    assert np.all(angles_of(g1) <= np.deg2rad(45) + 1e-12) and np.all(np.abs(v1) <= np.deg2rad(3))


@pytest.mark.parametrize("group, settings", [
    (SO3, dict(distribution="haar", max_angle_deg=90, max_omega_deg_s=5)),
    (SO3, dict(distribution="uniform_angle", max_angle_deg=40)),
    (Rn(2), dict(max_position=2.0, max_velocity=1.0)),
])
def test_states_drawn_for_a_batch_are_each_seeds_own(group, settings):
    seeds = [3, 7, 11, 2**32 - 1]
    g, v = random_states_batch(group, 4, seeds, **settings)
    assert g.shape == (4, 4, group.matrix_dim, group.matrix_dim) and v.shape == (4, 4, group.dim)
    for b, seed in enumerate(seeds):
        g1, v1 = random_states(group, 4, seed, **settings)
        np.testing.assert_array_equal(g[b], g1)
        np.testing.assert_array_equal(v[b], v1)
