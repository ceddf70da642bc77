"""Secondary objectives (bfr_qp.objectives) against their formulas and finite differences.

docs/objectives.md: the clearance distance ``d`` from ``mj_geomDistance`` with
``grad d = (J2 - J1)^T n``, the penalty ``phi(d) = ((d_i - d) / d_i)^2`` below ``d_i``,
Yoshikawa's ``w = sqrt(det(J_T J_T^T))`` with its analytic gradient, and the weighted
sum. Gradients are checked against central differences (step 1e-6 rad) to 1e-7, at
configurations where pairs overlap, are apart, and lie on both sides of ``d_i``.
"""

from __future__ import annotations

import copy
import pickle

import mink
import mujoco
import numpy as np
import pytest

from bfr_qp.compiled import numpy_path
from bfr_qp.controller import DeviationController
from bfr_qp.deviation import Frame
from bfr_qp.exceptions import InvalidModelError, InvalidParameterError
from bfr_qp.joint_limits import JointLimitPotential
from bfr_qp.law import AnalyticController
from bfr_qp.objectives import (
    ClearanceObjective,
    GeomDistances,
    ManipulabilityObjective,
    SecondaryObjective,
    WeightedSum,
    body_geoms,
    check_objective,
)
from bfr_qp.objectives.clearance import clearance_gradient
from bfr_qp.objectives.distance import pair_distances
from bfr_qp.obstacles import Obstacle, robot_with_obstacles
from bfr_qp.paths import Circle, FixedOrientation, LinearTiming, NominalPath
from bfr_qp.qp import JointLimitObjective
from bfr_qp.region import Region

H = 1e-6
GRAD_TOL = 1e-7
ARM = ["link4", "link5", "link6", "link7"]
OBSTACLES = [
    Obstacle("fixture", "box", np.array([0.22, 0.29, 0.40]), np.array([0.06, 0.02, 0.05])),
    Obstacle("bar", "capsule", np.array([0.45, 0.0, 0.5]), np.array([0.03, 0.1]), [0.3, 0.2, 0]),
    Obstacle("table", "plane", np.array([0.0, 0.0, 0.15]), np.array([1.0, 1.0])),
]


def _path() -> NominalPath:
    return NominalPath(
        Circle(np.array([0.3, 0.0, 0.5]), 0.05), FixedOrientation(np.eye(3)), LinearTiming(2.0)
    )


def _fd(f, q: np.ndarray) -> np.ndarray:
    return np.array([(f(q + H * e) - f(q - H * e)) / (2 * H) for e in np.eye(q.size)])


@pytest.fixture(scope="module")
def scene():
    robot = robot_with_obstacles("panda", OBSTACLES, ARM)
    pairs = [(g, ob.name) for g in body_geoms(robot.model, ARM) for ob in OBSTACLES]
    return robot, pairs


def test_distance_gradients_match_finite_differences(scene) -> None:
    robot, pairs = scene
    distances = GeomDistances(robot.model, pairs)
    rng = np.random.default_rng(1)
    signs = set()
    for _ in range(6):
        q = robot.home + 0.4 * rng.standard_normal(robot.nq)
        result = distances.evaluate(q)
        fd = _fd(lambda x: distances.evaluate(x).distance, q).T
        assert np.abs(fd - result.gradient).max() < GRAD_TOL
        signs.update(np.sign(result.distance).astype(int).tolist())
    assert signs == {-1, 1}  # overlapping and separated pairs were both checked


def test_distance_is_mujocos_and_points_lie_on_the_surfaces(scene) -> None:
    """A box above a capsule: the distance of two known shapes, written out."""
    robot, _ = scene
    model = robot.model
    data = mujoco.MjData(model)
    data.qpos[:] = robot.home
    mujoco.mj_kinematics(model, data)
    link7 = body_geoms(model, ["link7"])[0]
    top = data.geom_xpos[link7] + 0.2 * np.array([0.0, 0.0, 1.0])
    box = Obstacle("lid", "box", top, np.array([0.1, 0.1, 0.01]))
    other = robot_with_obstacles("panda", [box], ["link7"])
    lid_pair = (body_geoms(other.model, ["link7"])[0], "lid")
    result = GeomDistances(other.model, [lid_pair]).evaluate(robot.home)
    # link7's capsule axis is vertical at home: half-length 0.0535, radius 0.04.
    R = data.geom_xmat[link7].reshape(3, 3)
    assert abs(R[2, 2]) == pytest.approx(1.0, abs=1e-9)
    expected = 0.2 - 0.0535 - 0.04 - 0.01
    assert result.distance[0] == pytest.approx(expected, abs=1e-9)
    assert np.linalg.norm(result.points[0, 3:] - result.points[0, :3]) == pytest.approx(
        expected, abs=1e-9
    )


def _witnesses(distances: GeomDistances, q: np.ndarray) -> tuple[np.ndarray, ...]:
    """What MuJoCo gives at ``q``, pair by pair: distances, witness points, ``(J1, J2)``."""
    model, data = distances.model, mujoco.MjData(distances.model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    P = len(distances.pairs)
    dist, fromto, jac = np.zeros(P), np.zeros((P, 6)), np.zeros((P, 2, 3, model.nv))
    for k, (g1, g2) in enumerate(distances.pairs):
        dist[k] = mujoco.mj_geomDistance(model, data, g1, g2, distances.distmax, fromto[k])
        for side, (g, point) in enumerate(((g1, fromto[k, :3]), (g2, fromto[k, 3:]))):
            mujoco.mj_jac(model, data, jac[k, side], None, point, model.geom_bodyid[g])
    return dist, fromto, jac, data.geom_xpos.copy()


def test_pair_distances_kernel_is_its_numpy_path_and_the_formula(scene) -> None:
    """``grad d = (J2 - J1)^T n``, ``n = (p2 - p1) / d``, capped pairs zero; both paths."""
    robot, pairs = scene
    distances = GeomDistances(robot.model, pairs, distmax=0.3)
    rng = np.random.default_rng(1)
    capped = computed = 0
    for _ in range(4):
        q = robot.home + 0.4 * rng.standard_normal(robot.nq)
        dist, fromto, jac, xpos = _witnesses(distances, q)
        outs = []
        for f in (pair_distances, numpy_path(pair_distances)):
            out = (np.full(dist.size, np.nan), np.full((dist.size, 7), np.nan))
            out += (np.full((dist.size, 6), np.nan),)
            f(dist, fromto, jac, xpos, distances.pairs, 0.3, *out)
            outs.append(out)
        for a, b in zip(*outs):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)
        near = dist < 0.3
        n = (fromto[:, 3:] - fromto[:, :3]) / dist[:, None]
        expected = np.einsum("kij,ki->kj", jac[:, 1] - jac[:, 0], n)
        np.testing.assert_allclose(outs[0][1][near], expected[near], rtol=0, atol=1e-14)
        assert np.all(outs[0][0][~near] == 0.3) and not np.any(outs[0][1][~near])
        assert not np.any(outs[0][2][~near])
        np.testing.assert_array_equal(outs[0][2][near], fromto[near])
        capped, computed = capped + int(np.sum(~near)), computed + int(np.sum(near))
    assert capped and computed
    # Touching geoms: coinciding witness points take the direction between the centres.
    dist, fromto, jac, xpos = _witnesses(distances, robot.home)
    fromto[0, 3:] = fromto[0, :3]
    dist[0] = 0.0
    grad = np.zeros((dist.size, robot.nv))
    pair_distances(
        dist,
        fromto,
        jac,
        xpos,
        distances.pairs,
        0.2,
        np.zeros(dist.size),
        grad,
        np.zeros((dist.size, 6)),
    )
    c = xpos[distances.pairs[0, 1]] - xpos[distances.pairs[0, 0]]
    expected = (jac[0, 1] - jac[0, 0]).T @ (c / np.linalg.norm(c))
    np.testing.assert_allclose(grad[0], expected, rtol=0, atol=1e-14)


def test_geom_distances_caches_the_last_q_and_never_rewrites_a_result(scene) -> None:
    robot, pairs = scene
    distances = GeomDistances(robot.model, pairs)
    q = robot.home.copy()
    first = distances.evaluate(q)
    kept = [first.distance.copy(), first.gradient.copy(), first.points.copy()]
    assert distances.evaluate(q.copy()) is first  # the same q: the cached result
    other = distances.evaluate(q + 0.3)
    assert other is not first and not np.array_equal(other.distance, first.distance)
    for a, b in zip(kept, (first.distance, first.gradient, first.points)):
        np.testing.assert_array_equal(a, b)  # the earlier result is left as it was
    again = GeomDistances(robot.model, pairs).evaluate(q + 0.3)
    for a, b in zip(
        (other.distance, other.gradient, other.points),
        (again.distance, again.gradient, again.points),
    ):
        np.testing.assert_array_equal(a, b)  # buffers reused: same numbers as a fresh one


def test_geom_distances_copies_and_pickles_evaluate_as_the_original(scene) -> None:
    """A copy hands MuJoCo views of its own buffers, not of the original's (or copies)."""
    robot, pairs = scene
    distances = GeomDistances(robot.model, pairs)
    distances.evaluate(robot.home)
    rng = np.random.default_rng(6)
    for other in (copy.deepcopy(distances), pickle.loads(pickle.dumps(distances))):
        for _ in range(3):
            q = robot.home + 0.4 * rng.standard_normal(robot.nq)
            a, b = other.evaluate(q), GeomDistances(robot.model, pairs).evaluate(q)
            assert np.any(a.gradient)
            for x, y in zip((a.distance, a.gradient, a.points), (b.distance, b.gradient, b.points)):
                np.testing.assert_array_equal(x, y)


def test_clearance_gradient_kernel_is_its_numpy_path_and_the_formula() -> None:
    rng = np.random.default_rng(5)
    d = np.array([-0.02, 0.0, 0.03, 0.1, 0.15, 0.4])
    grad = rng.standard_normal((d.size, 7))
    slope = -2.0 * np.maximum(0.1 - d, 0.0) / 0.1**2
    for f in (clearance_gradient, numpy_path(clearance_gradient)):
        np.testing.assert_allclose(f(d, grad, 0.1), slope @ grad, rtol=0, atol=1e-12)
    d[2] = np.nan  # a NaN distance shows in the gradient, as np.maximum keeps it
    for f in (clearance_gradient, numpy_path(clearance_gradient)):
        assert np.all(np.isnan(f(d, grad, 0.1)))


def test_clearance_penalty_and_gradient(scene) -> None:
    robot, pairs = scene
    objective = ClearanceObjective(robot.model, pairs, influence=0.1)
    rng = np.random.default_rng(2)
    active = 0
    for _ in range(6):
        q = robot.home + 0.4 * rng.standard_normal(robot.nq)
        d = GeomDistances(robot.model, pairs).evaluate(q).distance
        phi = np.where(d < 0.1, ((0.1 - d) / 0.1) ** 2, 0.0)
        assert objective.value(q) == pytest.approx(float(phi.sum()), abs=1e-12)
        assert np.abs(_fd(objective.value, q) - objective.gradient(q)).max() < 1e-6
        active += int(np.count_nonzero(d < 0.1))
    assert active > 0


def test_clearance_vanishes_beyond_the_influence_distance(scene) -> None:
    robot, pairs = scene
    objective = ClearanceObjective(robot.model, pairs[:1], influence=0.01)
    q = robot.home
    d = GeomDistances(robot.model, pairs[:1]).evaluate(q).distance[0]
    assert d > 0.01
    assert objective.value(q) == 0.0
    assert not np.any(objective.gradient(q))


@pytest.mark.parametrize("rows", [[0, 1, 2, 3, 4], [0, 1, 2, 3, 4, 5], [2, 3, 4]])
@pytest.mark.parametrize("name", ["panda", "iiwa14"])
def test_manipulability_gradient_matches_finite_differences(
    request, name: str, rows: list[int]
) -> None:
    robot = request.getfixturevalue("iiwa14" if name == "iiwa14" else "panda")
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    objective = ManipulabilityObjective(frame, rows)
    rng = np.random.default_rng(3)
    data = mujoco.MjData(robot.model)
    for _ in range(4):
        q = robot.home + 0.3 * rng.standard_normal(robot.nq)
        data.qpos[:] = q
        mujoco.mj_kinematics(robot.model, data)
        mujoco.mj_comPos(robot.model, data)
        R, _ = frame.pose(data)
        J = frame.jacobian(data)
        J_T = np.concatenate((R.T @ J[:3], R.T @ J[3:]))[rows]
        w = np.sqrt(np.linalg.det(J_T @ J_T.T))
        assert objective.measure(q) == pytest.approx(w, rel=1e-12)
        assert objective.value(q) == pytest.approx(-w, rel=1e-12)
        fd = _fd(objective.value, q)
        assert np.abs(fd - objective.gradient(q)).max() < GRAD_TOL


def test_weighted_sum_is_the_sum(scene) -> None:
    robot, pairs = scene
    limits = JointLimitPotential(robot.model)
    clearance = ClearanceObjective(robot.model, pairs, influence=0.1)
    total = WeightedSum([(2.0, limits), (0.5, clearance)])
    q = robot.home + 0.2
    assert total.value(q) == pytest.approx(2.0 * limits.value(q) + 0.5 * clearance.value(q))
    expected = 2.0 * limits.gradient(q) + 0.5 * clearance.gradient(q)
    assert np.allclose(total.gradient(q), expected, rtol=0.0, atol=1e-15)
    assert total.values(q) == pytest.approx([limits.value(q), clearance.value(q)])


def test_joint_limit_potential_is_the_default_objective(panda) -> None:
    """Defaults unchanged: the controllers use the joint-limit potential's numbers."""
    path = _path()
    region = Region.from_axes(
        tracked=["x", "y", "z"], bounded={"rx": (-0.2, 0.2)}, free=["ry", "rz"]
    )
    controller = DeviationController(panda, path, region, kn=3.0)
    assert isinstance(controller.secondary_objective, JointLimitPotential)
    q = panda.home + 0.1
    assert np.array_equal(controller.secondary_velocity(q), -3.0 * controller.potential.gradient(q))
    assert isinstance(controller.potential, SecondaryObjective)


def test_the_law_and_the_qp_use_the_given_objective(scene) -> None:
    robot, pairs = scene
    objective = ClearanceObjective(robot.model, pairs, influence=0.2)
    path = _path()
    region = Region.from_axes(
        tracked=["x", "y", "z"], bounded={"rx": (-0.2, 0.2)}, free=["ry", "rz"]
    )
    law = AnalyticController(robot, path, region, kn=2.0, objective=objective)
    q = robot.home + 0.1
    assert np.array_equal(law.secondary_velocity(q), -2.0 * objective.gradient(q))
    task = JointLimitObjective(objective, kn=2.0, dt=0.01)
    configuration = mink.Configuration(robot.model)
    configuration.update(q)
    assert np.allclose(task.target_displacement(q), -2.0 * objective.gradient(q) * 0.01)


def test_bad_input_raises(scene, panda) -> None:
    robot, pairs = scene
    with pytest.raises(InvalidParameterError, match="influence"):
        ClearanceObjective(robot.model, pairs, influence=0.0)
    with pytest.raises(InvalidParameterError, match="pairs"):
        GeomDistances(robot.model, [])
    with pytest.raises(InvalidModelError, match="nope"):
        GeomDistances(robot.model, [("nope", "fixture")])
    with pytest.raises(InvalidModelError, match="body"):
        body_geoms(robot.model, ["no_such_body"])
    frame = Frame(panda.model, panda.frame_name, panda.frame_type)
    with pytest.raises(InvalidParameterError, match="rows"):
        ManipulabilityObjective(frame, [0, 0])
    with pytest.raises(InvalidParameterError, match="rows"):
        ManipulabilityObjective(frame, [6])
    with pytest.raises(InvalidParameterError, match="terms"):
        WeightedSum([])
    with pytest.raises(InvalidParameterError, match="weight"):
        WeightedSum([(-1.0, JointLimitPotential(panda.model))])
    with pytest.raises(InvalidParameterError, match="SecondaryObjective"):
        check_objective(object(), panda.nv)
    with pytest.raises(InvalidParameterError, match="nv"):
        check_objective(JointLimitPotential(panda.model), panda.nv + 1)
    path = _path()
    region = Region.from_axes(tracked=["x", "y", "z", "rx", "ry"], free=["rz"])
    with pytest.raises(InvalidParameterError, match="objective"):
        AnalyticController(panda, path, region, objective="H")


def test_negative_target_is_the_target_negated(scene, panda) -> None:
    """``negative_target`` = ``-target_displacement`` bit for bit, scalar and per-joint gains."""
    robot, pairs = scene
    rng = np.random.default_rng(3)
    for potential in (JointLimitPotential(panda.model), ClearanceObjective(robot.model, pairs)):
        task = JointLimitObjective(potential, kn=2.5, dt=0.004)
        for gains in (None, rng.uniform(0.0, 5.0, 7)):
            task.gains = gains
            for _ in range(5):
                q = panda.home + 0.3 * rng.standard_normal(7)
                target = task.target_displacement(q)
                np.testing.assert_array_equal(task.negative_target(q), -target)
                gain = 2.5 if gains is None else gains
                np.testing.assert_array_equal(target, -gain * potential.gradient(q) * 0.004)
