"""Object search (SPEC 8) with known answers: Bayes update, detection function, angle sizes, the
sphere's tessellation and viewing directions, the laser, and greedy against the exhaustive optimum."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import ROOT
from scene.scenario import load_scenario
from search.actions import ActionTable, Look
from search.belief import Belief, CubeGrid
from search.detection import AngleSize, angle_sizes, detection_values, reference_b0, to_reference
from search.knowledge import SensedSphere, Solidity
from search.planner import choose_look, look_cost
from scene.search_spec import Costs, Detection
from search.sphere import Tessellation, unit_vectors, view_directions
from search.world import SearchWorld, load_triangles

PAPER = Detection(w0_deg=41, h0_deg=39, near0=1.47, far0=3.01, peak=0.9)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 0.9))
def test_eq5_keeps_the_distribution_normalised(seed, p_outside):
    rng = np.random.default_rng(seed)
    belief = Belief(rng.random(50), p_outside)
    belief.p *= (1 - p_outside) / belief.p.sum()
    for _ in range(30):
        cubes = rng.choice(50, size=int(rng.integers(1, 50)), replace=False)
        belief.fail(cubes, rng.uniform(0, 0.99, size=len(cubes)))
        assert belief.total() == pytest.approx(1.0, abs=1e-12)
        assert (belief.p >= 0).all() and belief.p_outside >= 0


def test_beliefs_agree_whatever_order_the_failures_arrive_in():
    """Two searchers told the same failures in different orders (seed Lemma 1: eq 5 commutes)."""
    rng = np.random.default_rng(5)
    prior = rng.random(400)
    prior /= prior.sum() / 0.95
    failures = [(rng.choice(400, size=int(rng.integers(5, 300)), replace=False), None) for _ in range(40)]
    failures = [(cubes, rng.uniform(0, 0.95, size=len(cubes))) for cubes, _ in failures]
    first, second = Belief(prior.copy(), 0.05), Belief(prior.copy(), 0.05)
    for cubes, b in failures:
        first.fail(cubes, b)
    for k in rng.permutation(len(failures)):
        second.fail(*failures[k])
    assert np.max(np.abs(first.p - second.p)) <= 1e-12
    assert abs(first.p_outside - second.p_outside) <= 1e-12
    # and both equal Lemma 1's closed form
    weights = prior.copy()
    for cubes, b in failures:
        weights[cubes] *= 1 - b
    closed = weights / (weights.sum() + 0.05)
    assert np.max(np.abs(first.p - closed)) <= 1e-12


def test_angle_sizes_of_the_paper():
    """Section 8.2: <41, 39> deg over [1.47, 3.01] m gives <20.7, 19.7> deg over [3.01, 6.16] m."""
    sizes = angle_sizes(PAPER, depth=6.0)
    assert len(sizes) == 2
    assert math.degrees(sizes[1].w) == pytest.approx(20.7, abs=0.05)
    assert math.degrees(sizes[1].h) == pytest.approx(19.7, abs=0.1)  # eq 27 gives 19.62; the paper prints 19.7
    assert (sizes[1].near, sizes[1].far) == pytest.approx((3.01, 6.163), abs=5e-3)
    assert len(angle_sizes(PAPER, depth=2.9)) == 1  # the first layer reaches the whole depth
    assert len(angle_sizes(PAPER, depth=7.0)) == 3


def test_the_fast_detection_function_is_eqs_13_18_19_and_b0():
    rng = np.random.default_rng(1)
    size = angle_sizes(PAPER, depth=6.0)[1]
    offsets = rng.uniform(-7, 7, size=(5000, 3))
    pan, tilt = 0.7, 1.2
    fast = detection_values(offsets, pan, tilt, size, PAPER)
    from search.detection import camera_axes

    x, y, z = camera_axes(pan, tilt) @ offsets.T
    ahead = z > 0
    theta0, delta0, l0 = to_reference(np.arctan(x[ahead] / z[ahead]), np.arctan(y[ahead] / z[ahead]), z[ahead], size, PAPER)
    slow = np.zeros(len(offsets))
    slow[ahead] = PAPER.peak * reference_b0(theta0, delta0, l0, PAPER)
    assert np.max(np.abs(fast - slow)) <= 1e-9
    assert (fast > 0).sum() > 20  # the comparison saw points inside the view


def test_detection_peaks_at_the_image_centre_in_mid_range_and_vanishes_at_the_borders():
    size = AngleSize(math.radians(41), math.radians(39), 1.47, 3.01)
    mid = (1.47 + 3.01) / 2
    axis = np.array([[0.0, 0.0, mid]])  # pan 0, tilt 0 looks up +z
    assert detection_values(axis, 0.0, 0.0, size, PAPER)[0] == pytest.approx(0.9)
    for distance in (1.47, 3.01, 1.4, 3.1):
        assert detection_values(np.array([[0.0, 0.0, distance]]), 0.0, 0.0, size, PAPER)[0] == 0.0
    edge = mid * math.tan(math.radians(41) / 2)
    # image x is (-sin pan, cos pan, 0) = +y at pan 0
    assert detection_values(np.array([[0.0, edge * 0.999, mid]]), 0.0, 0.0, size, PAPER)[0] < 0.01
    assert detection_values(np.array([[0.0, edge * 1.001, mid]]), 0.0, 0.0, size, PAPER)[0] == 0.0
    assert detection_values(np.array([[0.0, 0.0, -mid]]), 0.0, 0.0, size, PAPER)[0] == 0.0  # behind


@pytest.mark.parametrize("divisions", [8, 20, 36])
def test_tessellation_partitions_the_sphere_into_near_equal_patches(divisions):
    tessellation = Tessellation.of(divisions)
    pan, tilt = tessellation.centres()
    assert (tessellation.patch_of(unit_vectors(pan, tilt)) == np.arange(len(pan))).all()
    rng = np.random.default_rng(divisions)
    directions = rng.normal(size=(20000, 3))
    counts = np.bincount(tessellation.patch_of(directions), minlength=len(pan))
    alpha = tessellation.alpha
    # patch solid angles from the slice bounds: each slice's area split by its pan steps
    areas = []
    for i, (count, step) in enumerate(zip(tessellation.pans, tessellation.steps)):
        band = 2 * math.pi * (math.cos(i * alpha) - math.cos((i + 1) * alpha))
        widths = np.minimum(step, 2 * math.pi - np.arange(count) * step)
        areas += list(band * widths / (2 * math.pi))
    assert sum(areas) == pytest.approx(4 * math.pi)
    areas = np.array(areas)
    # the two polar caps are one patch each (eq 24 leaves them whole); the last patch of a slice is short
    body = areas[1:-1]
    full = body > 0.5 * np.median(body)
    assert np.ptp(body[full]) / np.median(body) < 0.6
    expected = np.array(areas) / (4 * math.pi) * len(directions)
    assert np.abs(counts - expected).max() < 6 * np.sqrt(expected.max()) + 5


@pytest.mark.parametrize("alpha_deg", [45.0, 20.7, 12.0])
def test_viewing_directions_cover_the_whole_sphere(alpha_deg):
    """Section 6.2: every direction falls inside the square view of some enumerated direction."""
    alpha = math.radians(alpha_deg)
    views = view_directions(alpha)
    rng = np.random.default_rng(3)
    directions = rng.normal(size=(4000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    from search.detection import camera_axes

    covered = np.zeros(len(directions), dtype=bool)
    for pan, tilt in views:
        x, y, z = camera_axes(pan, tilt) @ directions.T
        with np.errstate(divide="ignore", invalid="ignore"):
            inside = (z > 0) & (np.abs(x / z) <= math.tan(alpha / 2)) & (np.abs(y / z) <= math.tan(alpha / 2))
        covered |= inside
    assert covered.all(), f"{(~covered).sum()} directions uncovered by {len(views)} views"
    assert len(views) < 3 * 4 * math.pi / alpha ** 2  # and not wastefully many


def test_laser_ranges_in_an_empty_room_are_the_distances_to_the_walls():
    scenario = load_scenario(ROOT / "scenarios" / "search_sim2_sigma1_5.yaml")
    spec = scenario.spec.search
    world = SearchWorld(spec, load_triangles(scenario), scenario.seed)
    origin = np.array([4.5, 1.0, 1.5])
    directions = SensedSphere.directions(Tessellation.of(spec.sphere_divisions))
    ranges = world.laser(origin, directions)
    assert np.allclose(ranges, world.to_boundary(origin, directions), atol=1e-5)
    assert world.to_boundary(origin, np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]])) == pytest.approx([0.5, 1.0, 1.0])


def test_the_obstacle_hides_the_cubes_behind_it_and_is_registered_solid():
    scenario = load_scenario(ROOT / "scenarios" / "search_sim1.yaml")
    spec = scenario.spec.search
    world = SearchWorld(spec, load_triangles(scenario), scenario.seed)
    grid = CubeGrid.of(spec)
    tessellation = Tessellation.of(spec.sphere_divisions)
    origin = np.array([4.5, 2.5, 1.5])  # facing the obstacle x in [2.0, 2.5], y in [0.65, 4.35], z < 1.9
    sphere = SensedSphere(origin, world.laser(origin, SensedSphere.directions(tessellation)), tessellation)
    behind, before = np.array([[1.0, 2.5, 1.0]]), np.array([[3.5, 2.5, 1.0]])
    assert not sphere.examinable(behind)[0] and sphere.examinable(before)[0]
    assert not world.sees(origin, behind)[0] and world.sees(origin, before)[0]
    solidity = Solidity(grid)
    solidity.register(sphere)
    solid = grid.centres()[solidity.solid]
    assert len(solid) > 0
    assert np.all((solid[:, 0] > 1.95) & (solid[:, 0] < 2.55) & (solid[:, 2] < 1.95))  # only the obstacle's face
    # the platform cannot drive through the obstacle, but along it
    assert not solidity.path_open(np.array([4.5, 2.5]), np.array([[1.0, 2.5]]), 0.3, 1.5)[0]
    assert solidity.path_open(np.array([4.5, 2.5]), np.array([[4.5, 4.5]]), 0.3, 1.5)[0]


# ---- greedy against the exhaustive optimum (seed appendix B; 1996 Lemma 7) -----------------------------

def synthetic_table(influences, axes) -> ActionTable:
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    looks = [Look(float(math.atan2(a[1], a[0])) % (2 * math.pi), float(math.acos(np.clip(a[2], -1, 1))), 0) for a in axes]
    return ActionTable(np.zeros(3), looks, [np.asarray(c, dtype=np.int64) for c, _ in influences],
                       [np.asarray(b, dtype=float) for _, b in influences])


def detected_by(prior, p_outside, table, chosen) -> float:
    """P[F] of a set of looks (order-free, Lemma 2): 1 - P(target missed by every one)."""
    weights = prior.copy()
    for k in chosen:
        weights[table.cubes[k]] *= 1 - table.b[k]
    return 1 - weights.sum() - p_outside


def greedy_run(prior, p_outside, table, costs, budget):
    belief, used, axis, clock = Belief(prior.copy(), p_outside), set(), np.array([1.0, 0, 0]), 0.0
    while True:
        k = choose_look("greedy", belief, table, used, axis, costs, 0.0, np.random.default_rng(0))
        if k is None:
            return used
        cost = look_cost(costs, axis, table.looks[k])
        if clock + cost > budget + 1e-12:
            return used
        used.add(k)
        clock, axis = clock + cost, table.looks[k].axis()
        belief.fail(table.cubes[k], table.b[k])


def best_within_budget(prior, p_outside, table, costs, budget) -> float:
    best = 0.0
    for size in range(1, len(table.looks) + 1):
        for order in itertools.permutations(range(len(table.looks)), size):
            axis, clock = np.array([1.0, 0, 0]), 0.0
            for k in order:
                clock += look_cost(costs, axis, table.looks[k])
                axis = table.looks[k].axis()
            if clock <= budget + 1e-12:
                best = max(best, detected_by(prior, p_outside, table, order))
    return best


@pytest.mark.parametrize("seed", range(12))
def test_greedy_is_optimal_for_equal_costs_and_disjoint_influence_ranges(seed):
    rng = np.random.default_rng(seed)
    n, m = 60, 6
    prior = rng.random(n)
    prior /= prior.sum() / 0.9
    cubes = np.array_split(rng.permutation(n), m)
    table = synthetic_table([(c, rng.uniform(0.1, 0.95, len(c))) for c in cubes], rng.normal(size=(m, 3)) / 10 + [0, 0, 1])
    costs = Costs(look_s=2.0, pan_tilt_s_per_rad=0.0, move_s_per_m=0.0)
    for budget in (2.0, 6.0, 8.0):
        chosen = greedy_run(prior, 0.1, table, costs, budget)
        assert detected_by(prior, 0.1, table, chosen) == pytest.approx(
            best_within_budget(prior, 0.1, table, costs, budget), abs=1e-12)


def test_greedy_never_beats_the_optimum_on_small_random_instances(capsys):
    gaps = []
    for seed in range(25):
        rng = np.random.default_rng(100 + seed)
        n, m = 30, 5
        prior = rng.random(n)
        prior /= prior.sum()
        influences = [(rng.choice(n, size=int(rng.integers(3, 15)), replace=False), None) for _ in range(m)]
        influences = [(c, rng.uniform(0.1, 0.95, len(c))) for c, _ in influences]
        axes = rng.normal(size=(m, 3))
        table = synthetic_table(influences, axes)
        costs = Costs(look_s=1.0, pan_tilt_s_per_rad=1.0, move_s_per_m=0.0)
        budget = float(rng.uniform(2, 8))
        greedy = detected_by(prior, 0.0, table, greedy_run(prior, 0.0, table, costs, budget))
        best = best_within_budget(prior, 0.0, table, costs, budget)
        assert greedy <= best + 1e-12
        gaps.append(best - greedy)
    with capsys.disabled():
        print(f"\ngreedy vs exhaustive P[F] on 25 small instances: mean gap {np.mean(gaps):.4f}, "
              f"max {np.max(gaps):.4f}, optimal in {sum(g < 1e-12 for g in gaps)}")
    assert max(gaps) > 0  # overlapping ranges and turning costs: greedy is not always optimal here
