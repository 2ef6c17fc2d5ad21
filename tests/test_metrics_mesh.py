import numpy as np
import pytest
import trimesh

from geometry.camera import look_at
from metrics import fixtures
from metrics.mesh import AtlasProtocol, CulledProtocol, mesh_metrics, point_metrics
from metrics.points import nearest_distances

MESH_CASES = list(fixtures.cases("mesh"))
K = np.array([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]])
# the culled protocol's sampling, made smaller to keep the tests quick
FEW = 40_000


def cameras_around(centre, distance):
    """Six cameras on the axes around centre, looking at it, 120 x 160."""
    centre = np.asarray(centre, float)
    dirs = np.concatenate([np.eye(3), -np.eye(3)])
    return [(K, look_at(centre + distance * d, centre), (120, 160)) for d in dirs]


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=6)  # 40 962 vertices, about 2 cm apart


@pytest.fixture(scope="module")
def cams():
    return cameras_around((0, 0, 0), 3.0)


def scaled(mesh, factor):
    out = mesh.copy()
    out.apply_scale(factor)
    return out


@pytest.mark.parametrize("case", MESH_CASES, ids=[c.name for c in MESH_CASES])
def test_point_metrics_match_the_hand_derived_fixture_values(case):
    got = point_metrics(**case.inputs, **case.options)
    for key, want in case.expected.items():
        assert case.check(key, got[key]), f"{case.name}: {key} = {got[key]}, expected {want}"


def test_precision_and_recall_swap_when_the_arguments_swap(rng):
    a = rng.uniform(0, 1, (3000, 3))
    b = np.concatenate([a[:2000] + rng.normal(0, 0.02, (2000, 3)), rng.uniform(2, 3, (500, 3))])
    ab, ba = point_metrics(a, b), point_metrics(b, a)
    assert ab["prec"] == ba["recall"] and ab["recall"] == ba["prec"]
    assert ab["acc"] == ba["comp"] and ab["comp"] == ba["acc"]
    assert ab["prec"] != ab["recall"]  # the case is asymmetric, so a swap would show


def test_fscore_is_the_harmonic_mean_and_distances_are_euclidean():
    gt = np.array([[0.0, 0, 0], [1, 0, 0]])
    pred = np.array([[0.03, 0.04, 0], [5, 0, 0]])  # 5 cm (not below 5 cm) and 4 m away
    m = point_metrics(pred, gt, threshold=0.05)
    assert m["acc"] == pytest.approx((0.05 + 4.0) / 2)
    assert m["prec"] == 0.0 and m["recall"] == 0.0 and m["fscore"] == 0.0
    m = point_metrics(pred, gt, threshold=0.051)
    assert m["prec"] == 0.5 and m["recall"] == 0.5 and m["fscore"] == pytest.approx(0.5)
    capped = point_metrics(pred, gt, threshold=0.051, max_distance=1.0)
    assert capped["acc"] == pytest.approx((0.05 + 1.0) / 2)


def test_nearest_distances_match_brute_force(rng):
    q, p = rng.normal(size=(300, 3)), rng.normal(size=(400, 3))
    brute = np.sqrt(((q[:, None] - p[None]) ** 2).sum(-1)).min(1)
    np.testing.assert_allclose(nearest_distances(q, p), brute, atol=1e-12)


@pytest.mark.parametrize("protocol", ["atlas", "culled"])
def test_an_empty_or_missing_prediction_scores_zero_at_the_protocols_cap_never_raises(sphere, cams, protocol):
    for pred in (None, trimesh.Trimesh()):
        m = mesh_metrics(pred, sphere, protocol, cams, n_points=FEW) if protocol == "culled" else \
            mesh_metrics(pred, sphere, protocol, cams)
        assert m["acc"] == m["comp"] == m["chamfer"] == 1.0  # counted in means at 1 m, never inf
        assert m["prec"] == m["recall"] == m["fscore"] == 0.0 and m["n_pred"] == 0


def test_atlas_protocol_sphere_against_itself(sphere, cams):
    m = mesh_metrics(sphere, sphere, "atlas", cams)
    assert m["prec"] == 1.0 and m["recall"] == 1.0 and m["fscore"] == 1.0
    # not 0: re-fused vertices on a 4 cm grid against GT vertices 2 cm apart
    assert m["acc"] < 0.012 and m["comp"] < 0.02


def test_atlas_protocol_sphere_moved_3_and_7_cm(sphere, cams):
    m3 = mesh_metrics(scaled(sphere, 1.03), sphere, "atlas", cams)
    # the 4 cm re-fusion moves vertices by up to about 1.2 cm, so a few points of a
    # 3 cm offset cross 5 cm; far from 0.5, and the distances sit at the offset
    assert m3["fscore"] > 0.98
    assert m3["acc"] == pytest.approx(0.03, abs=0.005)
    m7 = mesh_metrics(scaled(sphere, 1.07), sphere, "atlas", cams)
    assert m7["fscore"] == 0.0 and m7["prec"] == 0.0 and m7["recall"] == 0.0
    assert m7["acc"] == pytest.approx(0.07, abs=0.005) and m7["comp"] == pytest.approx(0.07, abs=0.005)


def test_atlas_trim_removes_surfaces_no_camera_saw(sphere, cams):
    hidden = trimesh.creation.box(extents=[0.6, 0.6, 0.6])  # inside the sphere: never seen
    pred = trimesh.util.concatenate([sphere, hidden])
    trimmed = mesh_metrics(pred, sphere, "atlas", cams)
    raw = mesh_metrics(pred, sphere, "atlas", cams, trim=False)
    assert trimmed["prec"] == 1.0
    assert raw["prec"] < 1.0  # the box's vertices are far from the sphere


def test_culled_protocol_sphere_against_itself_and_moved(sphere, cams):
    m = mesh_metrics(sphere, sphere, "culled", cams, n_points=FEW)
    assert m["fscore"] == 1.0 and m["acc"] < 0.01 and m["n_pred_dropped"] == 0
    m3 = mesh_metrics(scaled(sphere, 1.03), sphere, "culled", cams, n_points=FEW)
    assert m3["fscore"] == 1.0 and m3["acc"] == pytest.approx(0.03, abs=0.003)
    m7 = mesh_metrics(scaled(sphere, 1.07), sphere, "culled", cams, n_points=FEW)
    assert m7["fscore"] == 0.0 and m7["acc"] == pytest.approx(0.07, abs=0.003)


def test_culled_protocol_drops_points_outside_every_frustum_or_behind_the_gt(sphere, cams):
    far = trimesh.creation.icosphere(subdivisions=2, radius=0.3).apply_translation([0, 0, 20])
    inner = trimesh.creation.icosphere(subdivisions=2, radius=0.3)  # hidden inside the sphere
    pred = trimesh.util.concatenate([sphere, far, inner])
    m = mesh_metrics(pred, sphere, "culled", cams, n_points=FEW)
    share_hidden = (far.area + inner.area) / pred.area
    assert m["n_pred_dropped"] / FEW == pytest.approx(share_hidden, abs=0.01)
    assert m["prec"] == 1.0 and m["fscore"] == 1.0


def test_cube_missing_one_face_loses_the_face_in_comp_and_recall():
    box = trimesh.creation.box(bounds=[[0, 0, 0], [1, 1, 1]])
    open_box = trimesh.Trimesh(box.vertices, box.faces[box.face_normals[:, 2] < 0.5])
    cams = cameras_around((0.5, 0.5, 0.5), 3.0)
    full = mesh_metrics(box, box, "culled", cams, n_points=FEW)
    m = mesh_metrics(open_box, box, "culled", cams, n_points=FEW)
    # a GT point of the missing face is recalled only within 5 cm of a wall: a share
    # 1 - 0.9^2 = 0.19 of the face; its mean distance to the walls is 1/6
    assert m["recall"] == pytest.approx(1 - 0.81 / 6, abs=0.01)
    assert m["prec"] == 1.0
    assert m["comp"] - full["comp"] * 5 / 6 == pytest.approx(1 / 36, abs=0.002)
    swapped = mesh_metrics(box, open_box, "culled", cams, n_points=FEW)
    assert swapped["prec"] == pytest.approx(m["recall"], abs=0.01) and swapped["recall"] == 1.0


def test_protocols_are_dataclasses_with_the_paper_values_and_options_override_them(sphere, cams):
    assert AtlasProtocol().refuse_voxel == 0.04 and AtlasProtocol().down_sample == 0.02
    assert AtlasProtocol().threshold == 0.05 and CulledProtocol().max_distance == 1.0
    coarse = mesh_metrics(sphere, sphere, "atlas", cams, trim=False, down_sample=0.1)
    fine = mesh_metrics(sphere, sphere, AtlasProtocol(trim=False))
    assert coarse["n_gt"] < fine["n_gt"]
    moved = scaled(sphere, 1.01)  # 1 cm off: inside 5 cm, outside 5 mm
    assert mesh_metrics(moved, sphere, "atlas", trim=False)["prec"] == 1.0
    assert mesh_metrics(moved, sphere, "atlas", trim=False, threshold=0.005)["prec"] == 0.0
    with pytest.raises(ValueError, match="no option"):
        mesh_metrics(sphere, sphere, "atlas", cams, voxel=0.1)
    with pytest.raises(ValueError, match="unknown protocol"):
        mesh_metrics(sphere, sphere, "neuralrecon", cams)


@pytest.mark.parametrize("protocol", ["atlas", "culled"])
def test_protocols_that_look_through_cameras_say_so_when_they_get_none(sphere, protocol):
    with pytest.raises(ValueError, match="needs the evaluated cameras"):
        mesh_metrics(sphere, sphere, protocol, cameras=None)
    with pytest.raises(ValueError, match="camera 0"):
        mesh_metrics(sphere, sphere, protocol, cameras=[(np.eye(3), np.eye(3), (4, 4))])


def test_an_empty_gt_mesh_is_a_clear_error(sphere, cams):
    with pytest.raises(ValueError, match="GT mesh is empty"):
        mesh_metrics(sphere, trimesh.Trimesh(), "atlas", cams)
    with pytest.raises(ValueError, match="N x 3"):
        point_metrics(np.zeros((4, 2)), np.zeros((4, 3)))


def test_culled_sampling_is_seeded(sphere, cams):
    pred = scaled(sphere, 1.02)
    a = mesh_metrics(pred, sphere, "culled", cams, seed=3, n_points=5000)
    b = mesh_metrics(pred, sphere, "culled", cams, seed=3, n_points=5000)
    c = mesh_metrics(pred, sphere, "culled", cams, seed=4, n_points=5000)
    assert a["acc"] == b["acc"] and a["acc"] != c["acc"]



def test_on_a_rendered_room_atlas_keeps_unseen_gt_while_culled_drops_it(tiny_synthetic_scene):
    scene = tiny_synthetic_scene
    gt = scene.mesh()
    cams = [(scene.K_depth, pose, scene.depth_hw) for pose in scene.poses]
    culled = mesh_metrics(gt, gt, "culled", cams, n_points=FEW)
    # sampled points: a visible point at the edge of a tiny visible patch may lack a
    # visible GT sample within 5 cm
    assert culled["fscore"] > 0.999 and culled["n_pred_dropped"] > 0  # 20 frames miss some of the room
    atlas = mesh_metrics(gt, gt, "atlas", cams)
    # the trim re-fuses the rendered mesh at 4 cm and continues its rims by one voxel
    # (tsdf_to_mesh extend=1): at grazing angles and where a band continues behind an
    # occluder into surface the observed-only GT lacks, 0.4 % of the vertices (54 of 15 596;
    # 10 of 14 975 without the rim continuation, which cut recall to 0.92) lie more than
    # 5 cm off; everything else is on it
    assert atlas["prec"] > 0.995 and atlas["acc"] < 0.012
    # Atlas trims the prediction only: GT surfaces no camera saw count as missed
    assert 0.8 < atlas["recall"] < 1.0


def test_the_threshold_curve_of_a_sphere_grown_3cm_steps_from_0_to_1_between_2_and_5cm(sphere, cams):
    """Every point of a unit sphere lies 3 cm from the sphere of radius 1.03: the curve is 0
    below 3 cm and 1 above it (within the sampling's spacing), and its 5 cm point is the
    paper's column."""
    m = mesh_metrics(scaled(sphere, 1.03), sphere, "culled", cams, n_points=FEW, curve=(0.01, 0.02, 0.05, 0.1))
    for key in ("prec", "recall", "fscore"):
        assert m[f"{key}_1cm"] == m[f"{key}_2cm"] == 0.0, key
        assert m[f"{key}_5cm"] == m[key] and m[f"{key}_10cm"] == 1.0, key
    assert m["fscore_5cm"] > 0.99
    assert mesh_metrics(None, sphere, "culled", cams, n_points=FEW, curve=(0.02,))["fscore_2cm"] == 0.0
