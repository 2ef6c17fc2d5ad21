import numpy as np
import pytest

from geometry.types import TSDFVolume
from metrics import fixtures
from metrics.tsdf import align_to_grid, from_open3d, tsdf_l1

TSDF_CASES = list(fixtures.cases("tsdf"))


@pytest.mark.parametrize("case", TSDF_CASES, ids=[c.name for c in TSDF_CASES])
def test_l1_matches_the_hand_derived_fixture_values(case):
    got = tsdf_l1(**case.inputs)
    assert case.check("l1", got), f"{case.name}: L1 = {got}, expected {case.expected['l1']}"


def test_l1_is_the_mean_over_observed_voxels_free_space_included(rng):
    gt = np.ones((6, 5, 4), np.float32)
    gt[:2] = -1.0  # observed free space: 40 voxels
    gt[2] = rng.uniform(-1, 1, (5, 4))  # the band: 20 voxels
    pred = gt.copy()
    pred[0] += 0.5  # 20 free-space voxels off by 0.5
    pred[4:] = -1.0  # unobserved voxels: ignored however wrong
    assert tsdf_l1(pred, gt) == pytest.approx(20 * 0.5 / 60)


def test_an_origin_shift_of_two_voxels_is_aligned_in_every_axis(rng):
    vs = 0.04
    gt = TSDFVolume(np.array([1.0, 2.0, -0.5]), vs, rng.uniform(-1, 1, (8, 7, 6)).astype(np.float32))
    shift = np.array([2, -2, 1])
    # the prediction's grid: voxel j sits at GT voxel j + shift
    pred_t = np.full((8, 7, 6), 0.9, np.float32)
    pred_t[: 8 - 2, 2:, : 6 - 1] = gt.tsdf[2:, : 7 - 2, 1:]
    pred = TSDFVolume(gt.origin + shift * vs, vs, pred_t, np.ones_like(pred_t))
    aligned = align_to_grid(pred, gt)
    np.testing.assert_array_equal(aligned.origin, gt.origin)
    # every covered GT voxel holds the prediction of the voxel at the same world point
    np.testing.assert_array_equal(aligned.tsdf[2:, : 7 - 2, 1:], gt.tsdf[2:, : 7 - 2, 1:])
    # uncovered GT voxels are unobserved: tsdf 1, weight 0
    assert np.all(aligned.tsdf[:2] == 1) and np.all(aligned.weight[:2] == 0)
    assert np.all(aligned.tsdf[:, 5:] == 1) and np.all(aligned.tsdf[:, :, 0] == 1)
    covered = np.zeros(gt.shape, bool)
    covered[2:, :5, 1:] = True
    expected = np.mean(np.abs(np.where(covered, gt.tsdf, 1.0) - gt.tsdf))
    assert tsdf_l1(pred, gt) == pytest.approx(expected)


def test_grids_that_do_not_share_a_lattice_are_an_error():
    gt = TSDFVolume(np.zeros(3), 0.04, np.zeros((4, 4, 4), np.float32))
    half = TSDFVolume(np.array([0.02, 0, 0]), 0.04, np.zeros((4, 4, 4), np.float32))
    with pytest.raises(ValueError, match="not whole voxels"):
        tsdf_l1(half, gt)
    fine = TSDFVolume(np.zeros(3), 0.02, np.zeros((4, 4, 4), np.float32))
    with pytest.raises(ValueError, match="voxel sizes differ"):
        align_to_grid(fine, gt)
    with pytest.raises(ValueError, match="one grid"):
        tsdf_l1(np.zeros((4, 4, 4)), np.zeros((4, 4, 5)))
    with pytest.raises(ValueError, match="non-finite"):
        tsdf_l1(np.full((2, 2, 2), np.nan), np.zeros((2, 2, 2)))


def test_a_prediction_that_misses_the_gt_grid_counts_as_unobserved_everywhere():
    gt = TSDFVolume(np.zeros(3), 0.04, np.full((4, 4, 4), -1.0, np.float32))
    far = TSDFVolume(np.array([4.0, 0, 0]), 0.04, np.full((4, 4, 4), -1.0, np.float32))
    assert tsdf_l1(far, gt) == pytest.approx(2.0)


def test_open3d_sign_is_flipped_and_unobserved_voxels_become_one():
    o3d_tsdf = np.array([0.75, 0.0, -0.5, 0.25], np.float32).reshape(4, 1, 1)  # + in front in Open3D
    weight = np.array([2, 1, 1, 0], np.float32).reshape(4, 1, 1)
    np.testing.assert_array_equal(from_open3d(o3d_tsdf, weight).ravel(), [-0.75, 0.0, 0.5, 1.0])
