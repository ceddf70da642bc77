"""The README's library example runs as written and runs clean."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from bfr_qp.exceptions import BfrWarning

README = Path(__file__).resolve().parents[1] / "README.md"


def _example() -> str:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)
    assert blocks, "the README has no python example"
    return blocks[0]


def test_readme_example_runs_clean():
    scope: dict = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error", BfrWarning)  # no warning about limits or the run
        exec(compile(_example(), str(README), "exec"), scope)  # noqa: S102 - our own README
    robot, trajectory, region = scope["robot"], scope["trajectory"], scope["region"]
    assert trajectory.beyond_limits == {}
    assert all(info["joints_beyond_limits"] == () for info in trajectory.info)
    # No joint beyond its limits (the law has no hard joint limits: the example must not
    # ask for more than the region and the secondary task can give).
    beyond = np.maximum(trajectory.q - robot.upper, robot.lower - trajectory.q).max()
    assert beyond < 0.0, f"a joint goes {beyond:.3g} rad beyond its limit"
    # Region A held (docs/conventions.md section 5 tolerance).
    X = region.bounded
    d, lo, hi = trajectory.delta[:, X], trajectory.lo[:, X], trajectory.hi[:, X]
    ratio = np.where(d >= 0.0, d / hi, d / lo).max()
    assert ratio <= 1.0 + 1e-6, ratio
    # Tracking on the tracked axes within 1 mm.
    assert np.abs(trajectory.delta[:, region.tracked]).max() < 1e-3
