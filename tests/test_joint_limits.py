"""Tests of bfr_qp.joint_limits: H(q), its gradient, margins and violations."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from bfr_qp.compiled import numpy_path
from bfr_qp.exceptions import InvalidModelError, InvalidParameterError
from bfr_qp.joint_limits import JointLimitPotential, joint_limit_gradient
from bfr_qp.robots import load_robot

# Three hinges and a slide; the middle hinge "spin" has no limits.
TINY_MJCF = """
<mujoco model="tiny">
  <compiler angle="radian"/>
  <worldbody>
    <body name="l1">
      <joint name="j1" type="hinge" axis="0 0 1" range="-1 2" limited="true"/>
      <geom type="capsule" size="0.02" fromto="0 0 0 0.3 0 0"/>
      <body name="l2" pos="0.3 0 0">
        <joint name="spin" type="hinge" axis="1 0 0" limited="false"/>
        <geom type="capsule" size="0.02" fromto="0 0 0 0.3 0 0"/>
        <body name="l3" pos="0.3 0 0">
          <joint name="j3" type="hinge" axis="0 1 0" range="-0.5 0.5" limited="true"/>
          <geom type="capsule" size="0.02" fromto="0 0 0 0.2 0 0"/>
          <body name="l4" pos="0.2 0 0">
            <joint name="s4" type="slide" axis="1 0 0" range="0 0.1" limited="true"/>
            <geom type="sphere" size="0.02"/>
            <site name="tool"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def tiny() -> JointLimitPotential:
    return JointLimitPotential(mujoco.MjModel.from_xml_string(TINY_MJCF))


def fd_gradient(pot: JointLimitPotential, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    g = np.empty(q.size)
    for j in range(q.size):
        dq = np.zeros(q.size)
        dq[j] = h
        g[j] = (pot.value(q + dq) - pot.value(q - dq)) / (2.0 * h)
    return g


def test_tiny_model_limited_joints(tiny: JointLimitPotential) -> None:
    assert tiny.indices.tolist() == [0, 2, 3]
    assert tiny.lower.tolist() == [-1.0, -0.5, 0.0]
    assert tiny.upper.tolist() == [2.0, 0.5, 0.1]
    assert tiny.middle.tolist() == pytest.approx([0.5, 0.0, 0.05])


def test_value_at_known_points(tiny: JointLimitPotential) -> None:
    assert tiny.value(np.array([0.5, 123.0, 0.0, 0.05])) == 0.0
    # ((2 - 0.5)/3)^2 + ((0.25 - 0)/1)^2 + 0 = 0.25 + 0.0625
    assert tiny.value(np.array([2.0, -7.0, 0.25, 0.05])) == pytest.approx(0.3125)


def test_gradient_matches_finite_differences(tiny: JointLimitPotential) -> None:
    rng = np.random.default_rng(1)
    worst = 0.0
    for pot, nq in ((tiny, 4), (JointLimitPotential(load_robot("panda").model), 7)):
        for _ in range(20):
            q = rng.uniform(-3.0, 3.0, size=nq)
            # Limited joints from half a width below to half a width above their range.
            q[pot.indices] = pot.lower + pot.width * rng.uniform(-0.5, 1.5, size=pot.indices.size)
            worst = max(worst, np.abs(pot.gradient(q) - fd_gradient(pot, q)).max())
    assert worst < 1e-7, worst


def test_unlimited_joint_contributes_nothing(tiny: JointLimitPotential) -> None:
    rng = np.random.default_rng(2)
    q = rng.uniform(-1.0, 1.0, size=4)
    base = tiny.value(q)
    for spin in (-100.0, 0.0, 3.0, 1e4):
        q2 = q.copy()
        q2[1] = spin
        assert tiny.value(q2) == base
        assert tiny.gradient(q2)[1] == 0.0
        assert tiny.secondary_velocity(q2, 5.0)[1] == 0.0
    assert tiny.margins(q).shape == (3,)
    assert tiny.violation(q).shape == (3,)


@pytest.mark.parametrize("seed", range(20))
def test_gradient_kernel_paths_and_formula(tiny: JointLimitPotential, seed: int) -> None:
    """The kernel's numpy path and the library's call agree to 1e-15 relative (one product
    chain per entry: in practice bit for bit) and equal the formula
    ``2 (q - m) / w^2 * gain * dt`` on the limited joints, 0 elsewhere."""
    rng = np.random.default_rng(seed)
    for pot, nq in ((tiny, 4), (JointLimitPotential(load_robot("panda").model), 7)):
        q = rng.uniform(-3.0, 3.0, size=nq)
        gain, dt = rng.uniform(0.0, 20.0, size=nq), float(rng.uniform(1e-4, 1e-2))
        args = (q, pot.indices, pot.middle, pot._half_width_squared, gain, dt)
        outs = []
        for kernel in (numpy_path(joint_limit_gradient), joint_limit_gradient):
            out = np.full(nq, np.nan)
            kernel(*args, out)
            outs.append(out)
        np.testing.assert_allclose(outs[0], outs[1], rtol=1e-15, atol=0.0)
        expected = np.zeros(nq)
        idx = pot.indices
        expected[idx] = 2.0 * (q[idx] - pot.middle) / pot.width**2 * gain[idx] * dt
        np.testing.assert_allclose(outs[1], expected, rtol=1e-14, atol=0.0)
        # The public forms: gradient is the unit gain and step, exactly.
        assert np.array_equal(pot.scaled_gradient(q, np.ones(nq), 1.0), pot.gradient(q))
        assert np.array_equal(pot.scaled_gradient(q, gain, dt), outs[1])


def test_gradient_refuses_wrong_shapes(tiny: JointLimitPotential) -> None:
    with pytest.raises(InvalidParameterError, match="q must have shape"):
        tiny.gradient(np.zeros(3))
    with pytest.raises(InvalidParameterError, match="gain must have shape"):
        tiny.scaled_gradient(np.zeros(4), np.ones(2), 0.01)
    # Array-likes of the right shape are taken as floats.
    assert np.array_equal(tiny.gradient([0, 0, 0, 0]), tiny.gradient(np.zeros(4)))


def test_secondary_velocity(tiny: JointLimitPotential) -> None:
    q = np.array([1.5, 0.3, -0.4, 0.09])
    assert np.allclose(tiny.secondary_velocity(q, 2.5), -2.5 * tiny.gradient(q))
    # It points towards the middle of every limited joint.
    qn = tiny.secondary_velocity(q, 1.0)
    assert qn[0] < 0 and qn[2] > 0 and qn[3] < 0


def test_margins_inside_and_outside(tiny: JointLimitPotential) -> None:
    rng = np.random.default_rng(3)
    lo, hi = tiny.lower, tiny.upper
    for _ in range(50):
        q = np.zeros(4)
        q[[0, 2, 3]] = lo + (hi - lo) * rng.uniform(0.0, 1.0, size=3)
        mu = tiny.margins(q)
        assert np.all(mu >= 0.0) and np.all(mu <= 0.5)
        assert not tiny.violation(q).any()
    q = np.array([0.5, 0.0, 0.0, 0.05])  # all limited joints at mid-range
    assert tiny.margins(q).tolist() == pytest.approx([0.5, 0.5, 0.5])
    q = np.array([2.0, 0.0, -0.5, 0.0])  # on the limits
    assert tiny.margins(q).tolist() == pytest.approx([0.0, 0.0, 0.0])
    q = np.array([2.3, 0.0, -0.6, 0.12])  # beyond: negative, in fractions of the width
    assert tiny.margins(q).tolist() == pytest.approx([-0.1, -0.1, -0.2])
    assert tiny.violation(q).tolist() == pytest.approx([0.3, 0.1, 0.02])


def test_free_joint_model_is_refused() -> None:
    xml = """<mujoco><worldbody><body><freejoint/><geom size="0.1"/></body></worldbody></mujoco>"""
    with pytest.raises(InvalidModelError, match="hinge and slide"):
        JointLimitPotential(mujoco.MjModel.from_xml_string(xml))


def test_rows_of_configurations_give_each_row_its_values(tiny: JointLimitPotential) -> None:
    """margins, violation and values on (N, nq) match the single-configuration calls."""
    potential = tiny
    rng = np.random.default_rng(3)
    q = rng.uniform(-2.5, 2.5, size=(5, tiny.nv))
    q[0] = 0.0
    np.testing.assert_array_equal(potential.margins(q), [potential.margins(x) for x in q])
    np.testing.assert_array_equal(potential.violation(q), [potential.violation(x) for x in q])
    np.testing.assert_allclose(
        potential.values(q), [potential.value(x) for x in q], rtol=1e-15, atol=0.0
    )
    assert potential.violation(q).shape == (5, potential.indices.size)
    assert np.any(potential.violation(q) > 0.0)  # some rows beyond a limit
