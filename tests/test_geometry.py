"""Geometry with known answers: a cube from a hand-derived viewpoint, optics formulas,
eq 3.13 against a pinhole projection, the FOV boundary, occlusion and grazing rays."""
from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from conftest import CUBE_FACES, CUBE_VERTICES, OPTICS
from scene.candidates import CollisionWorld, candidate_positions, inside_closed_object, voxel_centres
from scene import facet_kernels
from scene.features import compute_features, edge_image_lengths, orientation_bits, view_geometry
from scene.model import SceneObject, build_scene, clean_mesh
from scene.loading import RawObject
from scene.optics import OpticsModel
from scene.scenario import Box, Optics
from scene.conflict import distances
from scene.utility import conflict_probability, coverage, local_utility, shared_counts
from scene.visibility import SegmentOccluder

THESIS_OPTICS = OpticsModel.from_spec(Optics(**OPTICS))


def scene_of(objects: dict[str, tuple[np.ndarray, np.ndarray]], targets=("Target1",), shift=(0.0, 0.0, 0.0)):
    world = np.eye(4)
    world[:3, 3] = shift
    built = [SceneObject(name, clean_mesh(RawObject(name, np.asarray(v, float), np.asarray(f)), world), name in targets)
             for name, (v, f) in objects.items()]
    built.sort(key=lambda obj: not obj.is_target)
    return build_scene(built)


def features_of(scene, positions, optics=THESIS_OPTICS, theta=75.0):
    return compute_features(scene.targets, optics, SegmentOccluder(scene), np.asarray(positions, float), theta)


# ---- the cube of thesis tables 4.1/4.2, derived by hand ---------------------------------------

def test_cube_from_front_matches_hand_derivation():
    """Camera at (0, -5, 0) looks at the centroid (origin) along +y.

    Near face y = -0.5 (depth 4.5): visible, in focus (near 1.317 m <= 4.5 <= far 4.83 m), facing the
    camera. Far face y = +0.5 (depth 5.5): hidden behind the near face, beyond the far limit.
    All 8 vertices lie within 8.9 deg of the axis, inside the 11.25 deg half angle. Every edge images to
    at least 0.3 mm, far above 2 px x 10 um. Side, top and bottom faces turn more than 90 deg away.
    """
    scene = scene_of({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    table = features_of(scene, [[0.0, -5.0, 0.0]])
    targets = scene.targets
    near = np.isclose(targets.vertices[:, 1], -0.5)
    assert table.bits("in_view", 0, 0).all()
    np.testing.assert_array_equal(table.bits("visible", 0, 0), near)
    np.testing.assert_array_equal(table.bits("in_focus", 0, 0), near)
    assert table.bits("resolved", 0, 0).all() and targets.n_edges == 18
    front = np.isclose(targets.face_normals[:, 1], -1.0)
    assert front.sum() == 2
    np.testing.assert_array_equal(table.bits("oriented", 0), front)
    np.testing.assert_array_equal(table.bits("inspected", 0, 0), front)
    # per-facet columns of table 4.1
    vis = table.bits("visible", 0, 0)[targets.faces].sum(axis=1)
    np.testing.assert_array_equal(vis, near[targets.faces].sum(axis=1))
    assert list(table.counts[0, 0]) == [4, 8, 4, 18, 2]
    # eq 4.3 by hand: 100 (0.4 4/8 + 0.15 8/8 + 0.15 4/8 + 0.15 18/18 + 0.15 2/12) = 60
    mu = local_utility(table.counts[0, 0], targets, (0.4, 0.15, 0.15, 0.15, 0.15))
    assert mu == pytest.approx(60.0)
    assert coverage(targets, table.bits("inspected", 0, 0))["all"] == pytest.approx(1 / 6)


def test_cube_from_corner_sees_three_faces():
    """From (2.1, -2, 1.9), with a 45 deg field of view, the faces x+, y-, z+ face the camera (63-69 deg
    from their normals, under 75), depths 2.6-4.3 m are in focus: 7 vertices visible, 6 facets inspected.
    The 8th vertex (-0.5, 0.5, -0.5) is behind the cube."""
    scene = scene_of({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    wide = OpticsModel(0.012, 0.003, 0.01207, 0.01, 1e-5, 1e-5, 2)
    table = features_of(scene, [[2.1, -2.0, 1.9]], wide)
    hidden = np.all(np.isclose(scene.targets.vertices, [-0.5, 0.5, -0.5]), axis=1)
    np.testing.assert_array_equal(table.bits("visible", 0, 0), ~hidden)
    normals = scene.targets.face_normals
    facing = np.isclose(normals @ np.array([1, -1, 1]) / 1.0, 1.0)
    np.testing.assert_array_equal(table.bits("inspected", 0, 0), facing)
    assert facing.sum() == 6


# ---- optics -----------------------------------------------------------------------------------

def test_depth_of_field_by_hand():
    """f = 10 mm, d = 10.1 mm -> D = 1.01 m; a = 5 mm, c_b = 10 um:
    near = 1.01 x 5e-5 / (5e-5 + 1e-5) = 0.841667, far = 1.01 x 5e-5 / (5e-5 - 1e-5) = 1.2625."""
    optics = OpticsModel(0.01, 0.005, 0.0101, 0.005, 0.00001, 0.00001, 2)
    assert optics.focus_distance == pytest.approx(1.01)
    assert 1 / optics.image_distance + 1 / optics.focus_distance == pytest.approx(1 / optics.focal_length)
    assert optics.near == pytest.approx(0.841666667)
    assert optics.far == pytest.approx(1.2625)
    assert optics.near < optics.focus_distance < optics.far


def test_far_limit_is_infinite_past_hyperfocal():
    optics = OpticsModel(0.01, 0.001, 0.0101, 0.005, 0.00001, 0.00001, 2)  # a f == c_b (D - f)
    assert optics.far == math.inf


def test_conflict_probability_by_hand():
    """Eq 4.6 as SPEC 4.2 reads it, scale 1 m, 3 live agents: two others 1 m and 3 m from the first position
    (s = 2, one recorded conflict: 1 / (2 x 2)), 0.25 m and 0.75 m from the second (s = 0.5: 1 - s)."""
    positions = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    others = np.array([[1.0, 0.0, 0.0], [-3.0, 0.0, 0.0]])
    others_near = np.array([[0.75, 0.0, 0.0], [-0.25, 0.0, 0.0]])
    far = conflict_probability(distances(positions[:1], others), np.array([1]), 3, 1.0)
    near = conflict_probability(distances(positions[1:], others_near), np.array([1]), 3, 1.0)
    assert far == pytest.approx([0.25]) and near == pytest.approx([0.5])
    assert conflict_probability(distances(positions, others[:0]), np.array([4, 4]), 3, 1.0).tolist() == [0.0, 0.0]


def test_fov_angle():
    assert math.degrees(THESIS_OPTICS.fov_full_angle) == pytest.approx(2 * math.degrees(math.atan(0.0048 / 0.02414)))


def single_point_scene(point) -> object:
    """A tiny triangle target with one vertex at ``point``."""
    p = np.asarray(point, float)
    vertices = np.array([p, p + [1e-3, 0, 0], p + [0, 0, 1e-3]])
    return scene_of({"Target1": (vertices, np.array([[0, 1, 2]]))})


def test_fov_boundary():
    """Two mirrored tiny triangles at z = +-h put the centroid on the y axis; a camera on that axis sees
    the vertex (0, 0, h) at atan(h / L) off its axis."""
    h, tiny = 0.1, 1e-7
    vertices = np.array([[0, 0, h], [tiny, 0, h], [0, 0, h + tiny], [0, 0, -h], [tiny, 0, -h], [0, 0, -h - tiny]])
    scene = scene_of({"Target1": (vertices, np.array([[0, 1, 2], [3, 5, 4]]))})
    probe = int(np.flatnonzero(np.all(np.isclose(scene.targets.vertices, [0, 0, h]), axis=1))[0])
    half = THESIS_OPTICS.fov_full_angle / 2
    for angle, expected in ((half - 1e-5, True), (half + 1e-5, False)):
        camera = scene.targets.centroids[0] - [0.0, h / math.tan(angle), 0.0]
        _, _, in_view, _ = view_geometry(scene.targets, THESIS_OPTICS, camera[None])
        assert bool(in_view[0, 0, probe]) is expected


def test_point_behind_camera_not_in_view():
    """A big triangle ahead (it pulls the centroid to y = 3) and a tiny one behind the camera at the origin:
    with a half angle of ~87 deg the tiny one would be inside the cone if the cone were two-sided."""
    vertices = np.array([[-1, 3, -1], [1, 3, -1], [0, 3, 1], [0, -1, 0], [1e-3, -1, 0], [0, -1, 1e-3]], float)
    scene = scene_of({"Target1": (vertices, np.array([[0, 1, 2], [3, 4, 5]]))})
    optics = OpticsModel(0.012, 0.003, 0.01207, 0.5, 1e-5, 1e-5, 2)
    _, depth, in_view, _ = view_geometry(scene.targets, optics, np.zeros((1, 3)))
    behind = scene.targets.vertices[:, 1] < 0
    assert (depth[0, 0, behind] < 0).all() and not in_view[0, 0, behind].any()
    assert in_view[0, 0, ~behind].all()


# ---- resolution, eq 3.13 ------------------------------------------------------------------------

def pinhole_length(a, b, camera, look, d):
    """Project both ends onto the image plane at distance d and measure the image."""
    up = np.cross(look, [0.3, 0.5, 0.8])
    up /= np.linalg.norm(up)
    side = np.cross(look, up)
    def image(p):
        rel = p - camera
        z = rel @ look
        return np.array([d * (rel @ side) / z, d * (rel @ up) / z])
    return float(np.linalg.norm(image(a) - image(b)))


def test_eq_3_13_equals_pinhole_projection():
    rng = np.random.default_rng(3)
    vertices = rng.uniform(-0.4, 0.4, size=(4, 3))
    scene = scene_of({"Target1": (vertices, np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]]))})
    targets = scene.targets
    cameras = rng.uniform(1.5, 3.0, size=(6, 3)) * rng.choice([-1, 1], size=(6, 3))
    look, depth, _, _ = view_geometry(targets, THESIS_OPTICS, cameras)
    lengths = edge_image_lengths(targets, THESIS_OPTICS, cameras, look, depth)
    for m in range(len(cameras)):
        for e, (i, j) in enumerate(targets.edges):
            expected = pinhole_length(targets.vertices[i], targets.vertices[j], cameras[m], look[m, 0],
                                      THESIS_OPTICS.image_distance)
            assert lengths[m, 0, e] == pytest.approx(expected, rel=1e-9)


def test_the_compiled_edges_and_facets_equal_their_numpy_statement():
    """facet_kernels against features.edge_image_lengths and orientation_bits, on a sphere from cameras
    all around (some inside the focus range, some at the resolution limit), bit for bit."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    targets = scene_of({"Target1": (sphere.vertices, sphere.faces)}).targets
    rng = np.random.default_rng(11)
    directions = rng.normal(size=(40, 3))
    cameras = directions / np.linalg.norm(directions, axis=1, keepdims=True) * rng.uniform(1.0, 12.0, size=(40, 1))
    look, depth, _, _ = view_geometry(targets, THESIS_OPTICS, cameras)
    lengths = edge_image_lengths(targets, THESIS_OPTICS, cameras, look, depth)
    positive = (depth[:, :, targets.edges[:, 0]] > 0) & (depth[:, :, targets.edges[:, 1]] > 0)
    expected = positive & (lengths >= THESIS_OPTICS.min_image_length)
    assert 0 < expected.mean() < 1  # the limit cuts through the cameras
    resolved = facet_kernels.resolved_edges(targets.vertices, targets.edges, cameras, look, depth,
                                            THESIS_OPTICS.image_distance, THESIS_OPTICS.min_image_length)
    assert np.array_equal(resolved, expected)
    theta = 75.0
    oriented = facet_kernels.oriented_facets(targets.vertices, targets.faces, targets.face_normals, cameras,
                                             math.cos(math.radians(theta)) - 1e-12)
    assert np.array_equal(oriented, orientation_bits(targets, cameras, theta).all(axis=2))


def test_short_edges_are_not_resolved():
    """At depth 4.5 m the longest edge (a 1.41 m diagonal) images to under 4 mm: 400 pixels of 10 um.
    Ask for 1000 and none resolve."""
    scene = scene_of({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    optics = OpticsModel(0.012, 0.003, 0.01207, 0.0048, 1e-5, 1e-5, 1000)
    table = features_of(scene, [[0.0, -5.0, 0.0]], optics)
    frontal = table.bits("resolved", 0, 0)
    assert not frontal.any()


# ---- occlusion --------------------------------------------------------------------------------

def test_sphere_far_side_is_self_occluded():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    scene = scene_of({"Target1": (sphere.vertices, sphere.faces)})
    camera = np.array([[10.0, 0.0, 0.0]])
    wide = OpticsModel(0.012, 0.003, 0.01207, 0.01, 1e-5, 1e-5, 2)
    visible = features_of(scene, camera, wide).bits("visible", 0, 0)
    x = scene.targets.vertices[:, 0]
    assert visible[x > 0.15].all()          # well inside the silhouette (at x = 0.1)
    assert not visible[x < 0.05].any()      # beyond it, hidden by the sphere itself


def test_wall_occludes_everything():
    wall = trimesh.creation.box(extents=(4.0, 0.1, 4.0))
    wall.apply_translation([0, -2.0, 0])
    scene = scene_of({"Target1": (CUBE_VERTICES, CUBE_FACES), "Wall": (wall.vertices, wall.faces)})
    table = features_of(scene, [[0.0, -5.0, 0.0]])
    assert table.bits("in_view", 0, 0).all()
    assert not table.bits("visible", 0, 0).any()
    assert not table.bits("inspected", 0, 0).any()


def test_grazing_rays_are_stable_under_translation():
    """A camera in the plane of the top face: its rays to the far top vertices run along the top face and
    touch the near top edge. Whatever the answer, it must repeat and survive moving everything."""
    cameras = np.array([[0.0, -5.0, 0.5], [0.5, -5.0, 0.5], [-3.0, -3.0, 0.5], [0.0, -5.0, -0.5]])
    objects = {"Target1": (CUBE_VERTICES, CUBE_FACES)}
    reference = features_of(scene_of(objects), cameras)
    for shift in ([0.0, 0.0, 0.0], [1e-3, -2e-3, 3e-3], [0.123456, 7.654321, -2.5], [100.0, -40.0, 12.0]):
        moved = features_of(scene_of(objects, shift=shift), cameras + shift)
        np.testing.assert_array_equal(moved.visible, reference.visible)
        np.testing.assert_array_equal(moved.inspected, reference.inspected)
    again = features_of(scene_of(objects), cameras)
    np.testing.assert_array_equal(again.visible, reference.visible)


def test_incident_triangles_never_occlude_their_vertex():
    """Looking straight along a face: its own triangles contain the ray but must not hide its vertices."""
    scene = scene_of({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    camera = np.array([[0.5, -5.0, 0.5]])  # on the line of the edge x = 0.5, z = 0.5
    visible = features_of(scene, camera).bits("visible", 0, 0)
    near_corner = np.all(np.isclose(scene.targets.vertices, [0.5, -0.5, 0.5]), axis=1)
    assert visible[near_corner].all()


# ---- candidates -------------------------------------------------------------------------------

def test_voxel_centres_count_and_order():
    centres = voxel_centres(Box(min=(0, 0, 0), max=(1.0, 0.5, 0.25)), 0.25)
    assert len(centres) == 4 * 2 * 1
    np.testing.assert_allclose(centres[0], [0.125, 0.125, 0.125])
    np.testing.assert_allclose(centres[1], [0.375, 0.125, 0.125])
    assert (centres <= [1.0, 0.5, 0.25]).all()


def test_candidates_inside_or_touching_are_dropped():
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    scene = scene_of({"Target1": (box.vertices, box.faces)})
    world = CollisionWorld.from_scene(scene)
    # voxel 0.5 over [-1.5, 1.5]: centres at +-1.25, +-0.75, +-0.25; inside the cube |c| < 0.5
    positions = candidate_positions(scene, world, Box(min=(-1.5,) * 3, max=(1.5,) * 3), 0.5, 0.3)
    assert len(positions) > 0
    centres = voxel_centres(Box(min=(-1.5,) * 3, max=(1.5,) * 3), 0.5)
    clearance = np.linalg.norm(np.maximum(np.abs(centres) - 0.5, 0.0), axis=1)  # distance to the cube
    expected = centres[clearance > 0.3]
    np.testing.assert_allclose(positions, expected)
    small = candidate_positions(scene, world, Box(min=(-1.5,) * 3, max=(1.5,) * 3), 0.5, 0.1)
    assert len(small) > len(positions)  # 0.75 clears the cube by 0.25 > 0.1


def test_a_floor_of_thousands_of_closed_objects_is_tested_for_inside_points():
    """1,500 closed crates (a 4,096-camera plant has 3,000 closed objects): each candidate inside one is
    found, and the process survives (it kept an Embree scene alive per object, and embreex crashed it
    with a segmentation fault past about a thousand)."""
    crate = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    objects = {f"Crate{k}": (crate.vertices + [k, 0.0, 0.0], crate.faces) for k in range(1500)}
    objects["Target1"] = (crate.vertices + [0.0, 5.0, 0.0], crate.faces)
    scene = scene_of(objects)
    points = np.array([[k + 0.1, 0.0, 0.0] for k in range(1500)] + [[k + 0.5, 0.0, 0.0] for k in range(1500)])
    inside = inside_closed_object(scene, CollisionWorld.from_scene(scene), points)
    assert inside[:1500].all() and not inside[1500:].any()


def _bowl() -> trimesh.Trimesh:
    """A sphere of radius 1 with its lower cap cut away: an open shell, as scans and glTF shells are."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    keep = sphere.triangles_center[:, 2] > -0.5
    return trimesh.Trimesh(sphere.vertices, sphere.faces[keep], process=True)


@pytest.mark.parametrize("shape", ["closed", "open"])
def test_the_self_occlusion_shortcut_answers_as_ray_casting_does(shape):
    """The shortcut applies to closed targets only (an open one has no eligible vertex), and where it
    applies it answers as plain ray casting: the same segments, with the shortcut switched off."""
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.0) if shape == "closed" else _bowl()
    assert mesh.is_watertight == (shape == "closed")
    scene = scene_of({"Target1": (mesh.vertices, mesh.faces)})
    rng = np.random.default_rng(4)
    directions = rng.normal(size=(30, 3))
    cameras = directions / np.linalg.norm(directions, axis=1, keepdims=True) * rng.uniform(1.5, 6.0, size=(30, 1))
    camera_index = np.repeat(np.arange(30), scene.targets.n_vertices)
    vertex_ids = np.tile(np.arange(scene.targets.n_vertices), 30)
    occluder = SegmentOccluder(scene)
    eligible = occluder._self_occlusion._row_of >= 0
    assert eligible.any() if shape == "closed" else not eligible.any()
    with_shortcut = occluder.occluded(cameras, camera_index, vertex_ids)
    occluder._self_occlusion._row_of = np.full_like(occluder._self_occlusion._row_of, -1)  # every segment cast
    assert np.array_equal(with_shortcut, occluder.occluded(cameras, camera_index, vertex_ids))
    assert 0.2 < with_shortcut.mean() < 0.8


def test_a_camera_inside_an_open_shell_is_a_candidate_and_inside_a_closed_one_is_not():
    """The inside test needs a closed surface: inside an open bowl nothing is inside, so only the body
    sphere's contact with the surface rules a candidate out; inside the closed sphere it is dropped."""
    centre = Box(min=(-0.1, -0.1, -0.1), max=(0.1, 0.1, 0.1))  # one voxel, at the origin
    for mesh, expected in ((_bowl(), 1), (trimesh.creation.icosphere(subdivisions=3, radius=1.0), 0)):
        scene = scene_of({"Target1": (mesh.vertices, mesh.faces)})
        assert len(candidate_positions(scene, CollisionWorld.from_scene(scene), centre, 0.2, 0.05)) == expected


def test_a_table_split_among_threads_is_the_table_computed_one_candidate_at_a_time():
    """compute_features splits each chunk of candidates among the worker threads; the parts, joined in
    order, are the rows a serial computation gives (chunks of one candidate are never split)."""
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    scene = scene_of({"Target1": (mesh.vertices, mesh.faces)})
    rng = np.random.default_rng(7)
    directions = rng.normal(size=(37, 3))
    positions = directions / np.linalg.norm(directions, axis=1, keepdims=True) * rng.uniform(3.0, 6.0, size=(37, 1))
    occluder = SegmentOccluder(scene)
    split = compute_features(scene.targets, THESIS_OPTICS, occluder, positions, 75.0)
    serial = compute_features(scene.targets, THESIS_OPTICS, occluder, positions, 75.0, chunk_size=1)
    for name in ("in_view", "visible", "in_focus", "resolved", "oriented", "inspected", "counts"):
        assert np.array_equal(getattr(split, name), getattr(serial, name)), name
    assert split.counts[:, 0, 0].std() > 0  # the candidates see different amounts: a shuffle would show


def test_map_ranges_covers_the_range_in_order_and_runs_nested_calls_on_one_thread():
    from scene import threads

    parts = threads.map_ranges(lambda start, stop: list(range(start, stop)), 11)
    assert [k for part in parts for k in part] == list(range(11))
    assert len(parts) == min(threads.workers(), 11)
    nested = threads.map_ranges(
        lambda start, stop: (start, stop, threads.map_ranges(lambda a, b: (a, b), stop - start)), 4)
    assert all(inner == [(0, stop - start)] for start, stop, inner in nested)
    assert threads.map_ranges(lambda start, stop: (start, stop), 5, minimum=6) == [(0, 5)]


def test_chunks_of_a_fine_mesh_hold_few_candidates_and_of_a_coarse_one_at_most_64():
    from types import SimpleNamespace

    from scene import threads
    from scene.features import CHUNK_PAIRS, MAX_CHUNK, chunk_size_for

    def size(vertices, targets):
        return chunk_size_for(SimpleNamespace(n_vertices=vertices, names=["T"] * targets))

    assert size(600, 4) == MAX_CHUNK
    fine = size(655_362, 1)  # the 1.3M-facet part of bench/visibility.py
    assert 1 <= fine <= CHUNK_PAIRS // 655_362 and (fine <= threads.workers() or fine % threads.workers() == 0)
    assert size(10_000_000, 2) == 1


def test_shared_vertices_by_hand():
    """V_int of eq 4.5: of each camera's visible vertices, those some other camera also sees."""
    visible = [np.array([0, 1, 2]), np.array([2, 3]), np.array([4]), np.array([1, 2, 5])]
    np.testing.assert_array_equal(shared_counts(visible, 6), [2, 1, 0, 2])
    assert len(shared_counts([], 6)) == 0
