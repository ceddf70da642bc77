"""Tests of bfr_qp.paths: pose, velocities against finite differences, validation."""

from __future__ import annotations

import numpy as np
import pytest

from bfr_qp import so3
from bfr_qp.exceptions import InvalidPathError
from bfr_qp.paths import (
    Circle,
    FixedOrientation,
    FixedPoint,
    Line,
    LinearTiming,
    MinimumJerkTiming,
    NominalPath,
    RotationAboutAxis,
    Waypoints,
)

DURATION = 3.0
H = 1e-6
R0 = so3.exp(np.array([0.3, -0.5, 1.1]))

POSITIONS = {
    "fixed_point": lambda: FixedPoint([0.4, -0.1, 0.5]),
    "line": lambda: Line([0.4, -0.1, 0.5], [0.1, 0.3, 0.2]),
    "circle": lambda: Circle([0.5, 0.0, 0.4], 0.15, normal=[0.2, -0.3, 1.0]),
    "circle_arc_cw": lambda: Circle(
        [0.5, 0.0, 0.4], 0.1, normal=[1.0, 0.0, 0.0], start_direction=[0, 0, 1], turns=-0.75
    ),
    "waypoints": lambda: Waypoints([[0.4, 0.0, 0.5], [0.5, 0.1, 0.5], [0.5, 0.1, 0.3]]),
}
ORIENTATIONS = {
    "fixed": lambda: FixedOrientation(R0),
    "rot_local": lambda: RotationAboutAxis(R0, [0.0, 0.0, 1.0], np.pi),
    "rot_local_oblique": lambda: RotationAboutAxis(R0, [1.0, 2.0, -0.5], -2.0),
    "rot_world": lambda: RotationAboutAxis(R0, [0.3, 1.0, 0.2], 1.5, frame="world"),
}
TIMINGS = {"linear": LinearTiming, "minimum_jerk": MinimumJerkTiming}


def fd_velocities(path: NominalPath, t: float) -> tuple[np.ndarray, np.ndarray]:
    """v = dp/dt and w = R(t) (log(R^T R(t+h)) - log(R^T R(t-h))) / 2h, central."""
    a, m, b = path.sample(t - H), path.sample(t), path.sample(t + H)
    v = (b.p - a.p) / (2.0 * H)
    w_body = (so3.log(m.R.T @ b.R) - so3.log(m.R.T @ a.R)) / (2.0 * H)
    return v, m.R @ w_body


def sample_times(rng: np.random.Generator) -> np.ndarray:
    return np.concatenate([[1e-3, DURATION / 2, DURATION - 1e-3], rng.uniform(0.01, 2.99, 10)])


@pytest.mark.parametrize("timing", list(TIMINGS))
@pytest.mark.parametrize("orientation", list(ORIENTATIONS))
@pytest.mark.parametrize("position", list(POSITIONS))
def test_velocities_match_finite_differences(position: str, orientation: str, timing: str) -> None:
    path = NominalPath(
        POSITIONS[position](), ORIENTATIONS[orientation](), TIMINGS[timing](DURATION)
    )
    rng = np.random.default_rng(5)
    for t in sample_times(rng):
        nominal = path.sample(t)
        v_fd, w_fd = fd_velocities(path, t)
        assert np.abs(nominal.v - v_fd).max() < 1e-7, (t, nominal.v, v_fd)
        assert np.abs(nominal.w - w_fd).max() < 1e-7, (t, nominal.w, w_fd)
        assert np.abs(nominal.R.T @ nominal.R - np.eye(3)).max() < 1e-12


def test_poses_of_the_primitives() -> None:
    line = NominalPath(Line([0, 0, 0], [1, 2, 3]), FixedOrientation(R0), LinearTiming(2.0))
    assert np.allclose(line.sample(1.0).p, [0.5, 1.0, 1.5])
    assert np.allclose(line.sample(2.0).p, [1, 2, 3])
    assert np.allclose(line.sample(0.5).v, [0.5, 1.0, 1.5])
    assert np.array_equal(line.sample(1.0).R, R0)
    assert line.sample(1.0).s == pytest.approx(0.5)

    circle = Circle([1.0, 0.0, 0.0], 0.2, normal=[0, 0, 1], start_direction=[0, 1, 0])
    p, _ = circle.evaluate(0.0)
    assert np.allclose(p, [1.0, 0.2, 0.0])
    p, _ = circle.evaluate(0.25)  # a quarter turn counter-clockwise about +z
    assert np.allclose(p, [0.8, 0.0, 0.0])
    p, _ = circle.evaluate(1.0)
    assert np.allclose(p, [1.0, 0.2, 0.0])

    rot = RotationAboutAxis(R0, [0, 0, 2.0], np.pi)
    R, _ = rot.evaluate(0.5)
    assert np.allclose(R, R0 @ so3.exp([0, 0, np.pi / 2]))
    rot_w = RotationAboutAxis(R0, [0, 0, 1.0], np.pi, frame="world")
    R, _ = rot_w.evaluate(0.5)
    assert np.allclose(R, so3.exp([0, 0, np.pi / 2]) @ R0)

    wp = Waypoints([[0, 0, 0], [1, 0, 0], [1, 3, 0]])
    assert np.allclose(wp.knots, [0.0, 0.25, 1.0])
    for s, expected in ((0.0, [0, 0, 0]), (0.25, [1, 0, 0]), (1.0, [1, 3, 0])):
        p, dp = wp.evaluate(s)
        assert np.allclose(p, expected)
        assert np.allclose(dp, 0.0)  # at rest at every waypoint


def test_timings() -> None:
    lin = LinearTiming(4.0)
    assert lin.evaluate(1.0) == pytest.approx((0.25, 0.25))
    mj = MinimumJerkTiming(4.0)
    assert mj.evaluate(0.0) == pytest.approx((0.0, 0.0))
    assert mj.evaluate(4.0) == pytest.approx((1.0, 0.0))
    assert mj.evaluate(2.0)[0] == pytest.approx(0.5)
    assert mj.evaluate(2.0)[1] == pytest.approx(1.875 / 4.0)


def test_hold_is_still() -> None:
    path = NominalPath.hold(R0, [0.1, 0.2, 0.3], 1.5)
    assert path.duration == 1.5
    for t in (0.0, 0.7, 1.5):
        n = path.sample(t)
        assert np.array_equal(n.p, [0.1, 0.2, 0.3]) and np.array_equal(n.R, R0)
        assert not n.v.any() and not n.w.any()


@pytest.mark.parametrize("t", [-1e-3, -1.0, DURATION + 1e-3, 100.0, np.nan, np.inf])
def test_sampling_outside_the_time_range_raises(t: float) -> None:
    path = NominalPath(POSITIONS["circle"](), ORIENTATIONS["rot_local"](), LinearTiming(DURATION))
    with pytest.raises(InvalidPathError, match="outside"):
        path.sample(t)


def test_sampling_at_the_ends_is_allowed() -> None:
    path = NominalPath(POSITIONS["line"](), ORIENTATIONS["fixed"](), LinearTiming(DURATION))
    assert path.sample(0.0).s == 0.0
    assert path.sample(DURATION).s == pytest.approx(1.0)
    assert path.sample(DURATION + 1e-12).s == pytest.approx(1.0)


@pytest.mark.parametrize(
    "make",
    [
        lambda: FixedPoint([0.0, 1.0]),
        lambda: FixedPoint([0.0, np.nan, 1.0]),
        lambda: Line([0, 0, 0], [1, 1]),
        lambda: Line([0, 0, np.inf], [1, 1, 1]),
        lambda: Circle([0, 0, 0], 0.0),
        lambda: Circle([0, 0, 0], -0.1),
        lambda: Circle([0, 0, 0], 0.1, normal=[0, 0, 0]),
        lambda: Circle([0, 0, 0], 0.1, normal=[0, 0, 1], start_direction=[0, 0, 2]),
        lambda: Circle([0, 0, 0], 0.1, turns=0.0),
        lambda: Circle([0, 0, 0], 0.1, turns=np.nan),
        lambda: Waypoints([[0, 0, 0]]),
        lambda: Waypoints([[0, 0, 0], [0, 0, 0]]),
        lambda: Waypoints([[0, 0], [1, 1]]),
        lambda: Waypoints([[0, 0, 0], [np.nan, 0, 0]]),
        lambda: FixedOrientation(np.eye(3) * 2.0),
        lambda: FixedOrientation(np.diag([1.0, 1.0, -1.0])),
        lambda: FixedOrientation(np.eye(2)),
        lambda: RotationAboutAxis(np.eye(3), [0, 0, 0], 1.0),
        lambda: RotationAboutAxis(np.eye(3), [0, 0, 1], np.inf),
        lambda: RotationAboutAxis(np.eye(3), [0, 0, 1], 1.0, frame="body"),
        lambda: LinearTiming(0.0),
        lambda: LinearTiming(-1.0),
        lambda: MinimumJerkTiming(np.nan),
        lambda: NominalPath(
            FixedOrientation(np.eye(3)), FixedOrientation(np.eye(3)), LinearTiming(1)
        ),
        lambda: NominalPath(FixedPoint([0, 0, 0]), FixedPoint([0, 0, 0]), LinearTiming(1)),
        lambda: NominalPath(FixedPoint([0, 0, 0]), FixedOrientation(np.eye(3)), 1.0),
    ],
)
def test_bad_constructor_inputs_raise(make) -> None:
    with pytest.raises(InvalidPathError):
        make()


@pytest.mark.parametrize("orientation", list(ORIENTATIONS))
@pytest.mark.parametrize("position", list(POSITIONS))
def test_a_repeated_sample_is_the_same_read_only_pose(position: str, orientation: str) -> None:
    """sample keeps its last pose: the same t gives it again, another t a new one."""
    path = NominalPath(POSITIONS[position](), ORIENTATIONS[orientation](), MinimumJerkTiming(3.0))
    first = path.sample(1.2)
    again = path.sample(1.2)
    assert again is first
    assert not any(a.flags.writeable for a in (first.R, first.p, first.v, first.w))
    other = path.sample(2.0)
    assert other.t == 2.0 and other is not first
    if position != "fixed_point":
        assert not np.array_equal(other.p, first.p)
    fresh = NominalPath(POSITIONS[position](), ORIENTATIONS[orientation](), MinimumJerkTiming(3.0))
    for got, want in zip(path.sample(1.2), fresh.sample(1.2)):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("orientation", list(ORIENTATIONS))
@pytest.mark.parametrize("position", list(POSITIONS))
def test_pose_is_the_samples_pose(position: str, orientation: str) -> None:
    """pose(t) gives sample(t)'s R and p (bit for bit, read-only), kept for the same t."""
    path = NominalPath(POSITIONS[position](), ORIENTATIONS[orientation](), MinimumJerkTiming(3.0))
    fresh = NominalPath(POSITIONS[position](), ORIENTATIONS[orientation](), MinimumJerkTiming(3.0))
    for t in (0.0, 0.4, 1.2, 2.9, 3.0):
        R, p = path.pose(t)
        want = fresh.sample(t)
        np.testing.assert_array_equal(R, want.R)
        np.testing.assert_array_equal(p, want.p)
        assert not R.flags.writeable and not p.flags.writeable
        again = path.pose(t)
        assert again[0] is R and again[1] is p
    sampled = path.sample(1.7)
    R, p = path.pose(1.7)
    assert R is sampled.R and p is sampled.p
    with pytest.raises(InvalidPathError, match="outside"):
        path.pose(3.5)


@pytest.mark.parametrize("orientation", list(ORIENTATIONS))
@pytest.mark.parametrize("position", list(POSITIONS))
def test_a_sample_at_the_last_poses_time_takes_its_parameter(
    position: str, orientation: str, monkeypatch
) -> None:
    """sample(t) after pose(t) (a closed loop's next step): the pose's (s, ds/dt), not
    evaluated again, and a fresh path's sample bit for bit."""
    path = NominalPath(POSITIONS[position](), ORIENTATIONS[orientation](), MinimumJerkTiming(3.0))
    fresh = NominalPath(POSITIONS[position](), ORIENTATIONS[orientation](), MinimumJerkTiming(3.0))
    calls = []
    parameter = path._parameter  # (the evaluation behind parameter's memo)
    monkeypatch.setattr(path, "_parameter", lambda t: calls.append(t) or parameter(t))
    for t in (0.4, 1.2, 3.0):
        path.sample(t - 0.1)
        path.pose(t)
        calls.clear()
        got = path.sample(t)
        assert calls == []
        for a, b in zip(got, fresh.sample(t), strict=True):
            np.testing.assert_array_equal(a, b)
        assert path.sample(t / 2).t == t / 2 and calls == [t / 2]  # another t: evaluated


class _WritableCurve(Line):
    """A curve that returns its own writable array (as a user's curve might)."""

    def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        self.point = np.array([s, 0.0, 0.0])
        return self.point, self._d


def test_a_curves_own_array_is_copied_not_frozen() -> None:
    curve = _WritableCurve([0.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    pose = NominalPath(curve, FixedOrientation(R0), LinearTiming(2.0)).sample(1.0)
    assert curve.point.flags.writeable and not pose.p.flags.writeable
    assert pose.p.tolist() == [0.5, 0.0, 0.0]


@pytest.mark.parametrize("position", POSITIONS)
@pytest.mark.parametrize("orientation", ORIENTATIONS)
def test_curve_sample_is_evaluate_scaled_bit_for_bit(position: str, orientation: str) -> None:
    """A curve's sample / position_at / rotation_at give evaluate's numbers exactly."""
    pos, ori = POSITIONS[position](), ORIENTATIONS[orientation]()
    for s, sdot in ((0.0, 0.7), (0.37, 1.3), (1.0, 0.0), (0.81, -0.4)):
        p, dp = pos.evaluate(s)
        p2, v = pos.sample(s, sdot)
        assert p2.tolist() == p.tolist() and v.tolist() == [x * sdot for x in dp.tolist()]
        assert pos.position_at(s).tolist() == p.tolist()
        R, w_s = ori.evaluate(s)
        R2, w = ori.sample(s, sdot)
        assert R2.tolist() == R.tolist() and w.tolist() == [x * sdot for x in w_s.tolist()]
        assert ori.rotation_at(s).tolist() == R.tolist()
        for arr in (p2, v, R2, w, pos.position_at(s), ori.rotation_at(s)):
            assert not arr.flags.writeable


def test_a_subclass_overriding_evaluate_alone_is_sampled_through_it() -> None:
    """A Line subclass with its own evaluate: sample and pose use that evaluate."""

    class Shifted(Line):
        def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray]:
            return np.array([s, 1.0, 2.0]), np.array([1.0, 0.0, 0.0])

    class Turned(FixedOrientation):
        def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray]:
            return so3.exp(np.array([0.0, 0.0, s])), np.array([0.0, 0.0, 1.0])

    path = NominalPath(Shifted([0.0] * 3, [1.0, 1.0, 1.0]), Turned(R0), LinearTiming(2.0))
    pose = path.sample(1.0)
    assert pose.p.tolist() == [0.5, 1.0, 2.0] and pose.v.tolist() == [0.5, 0.0, 0.0]
    np.testing.assert_array_equal(pose.R, so3.exp(np.array([0.0, 0.0, 0.5])))
    assert pose.w.tolist() == [0.0, 0.0, 0.5]
    R, p = path.pose(0.5)
    assert p.tolist() == [0.25, 1.0, 2.0]
    np.testing.assert_array_equal(R, so3.exp(np.array([0.0, 0.0, 0.25])))


def test_turned_rotation_kernel_compiled_equal_numpy_path_and_formula() -> None:
    """RotationAboutAxis's kernel against its numpy path (rtol 1e-12) and R0 exp(...) (1e-12)."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.paths import turned_rotation

    rng = np.random.default_rng(8)
    for local in (True, False):
        for _ in range(20):
            R0 = so3.exp(rng.normal(size=3))
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            angle, s = float(rng.uniform(-10, 10)), float(rng.uniform(0, 1))
            fast = turned_rotation(R0, axis, angle, s, local)
            slow = numpy_path(turned_rotation)(R0, axis, angle, s, local)
            np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-15)
            turn = so3.exp(axis * (angle * s))
            R = R0 @ turn if local else turn @ R0
            w = R @ axis * angle if local else axis * angle
            np.testing.assert_allclose(np.reshape(fast[:9], (3, 3)), R, atol=1e-12)
            np.testing.assert_allclose(fast[9:], w, atol=1e-12)
            curve = RotationAboutAxis(R0, axis, angle, "local" if local else "world")
            R_s, w_s = curve.sample(s, 0.7)
            assert not R_s.flags.writeable and not w_s.flags.writeable
            np.testing.assert_array_equal(R_s, curve.evaluate(s)[0])
            np.testing.assert_array_equal(w_s, curve.evaluate(s)[1] * 0.7)
            np.testing.assert_array_equal(curve.rotation_at(s), R_s)


def test_circle_sample_and_position_are_evaluate_numbers() -> None:
    """Circle's sample and position_at: evaluate's numbers bit for bit, read-only."""
    circle = Circle([0.5, 0.0, 0.4], 0.15, normal=[0.2, -0.3, 1.0], turns=-1.5)
    for s in np.linspace(0.0, 1.0, 17).tolist():
        p, dp = circle.evaluate(s)
        p_s, v = circle.sample(s, 0.37)
        np.testing.assert_array_equal(p_s, p)
        np.testing.assert_array_equal(v, dp * 0.37)
        np.testing.assert_array_equal(circle.position_at(s), p)
        assert not (p_s.flags.writeable or v.flags.writeable)
        angle = 2 * np.pi * -1.5 * s
        expected = circle.center + 0.15 * (np.cos(angle) * circle.e1 + np.sin(angle) * circle.e2)
        np.testing.assert_allclose(p, expected, atol=1e-15)


def test_waypoints_sample_and_position_are_the_segment_formula_bit_for_bit() -> None:
    """Waypoints in scalars: ``a + blend (b - a)`` and ``dblend (b - a)`` as numpy forms them."""
    pts = np.array([[0.4, 0.0, 0.5], [0.5, 0.1, 0.5], [0.5, 0.1, 0.3], [0.1, -0.2, 0.35]])
    curve = Waypoints(pts)
    knots = curve.knots
    for s in [*np.linspace(-0.1, 1.1, 41).tolist(), *knots.tolist()]:
        k = min(max(int(np.searchsorted(knots, s, side="right")) - 1, 0), len(knots) - 2)
        width = knots[k + 1] - knots[k]
        u = (s - knots[k]) / width
        blend = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
        dblend = 30.0 * u**2 * (1.0 - u) ** 2 / width
        a, b = pts[k], pts[k + 1]
        p, dp = curve.evaluate(s)
        assert p.tolist() == (a + blend * (b - a)).tolist()
        assert dp.tolist() == (dblend * (b - a)).tolist()
        p_s, v = curve.sample(s, 0.37)
        assert p_s.tolist() == p.tolist() and v.tolist() == (dp * 0.37).tolist()
        assert curve.position_at(s).tolist() == p.tolist()
        assert not (p.flags.writeable or p_s.flags.writeable or v.flags.writeable)


def test_parameter_at_the_last_pose_or_sample_is_the_timings() -> None:
    """parameter(t) at the t of the last pose or sample (kept, not evaluated again) is
    the timing's (s, ds/dt) bit for bit, and still validates any other t."""
    path = NominalPath(
        Line([0, 0, 0], [0.1, 0.2, 0.0]), FixedOrientation(np.eye(3)), MinimumJerkTiming(2.0)
    )
    for t in (0.0, 0.3, 1.1, 2.0):
        expected = path.timing.evaluate(t)
        path.pose(t)
        assert path.parameter(t) == expected
        path.sample(t + 1e-3 if t < 2.0 else t)
        assert path.parameter(t) == expected  # (the pose's, then the sample's)
        t_next = min(t + 1e-3, 2.0)
        path.sample(t_next)
        assert path.parameter(t_next) == path.timing.evaluate(t_next)
    with pytest.raises(InvalidPathError, match="outside"):
        path.parameter(2.5)
