"""Report writer: ``report.md``, ``results.json``, ``results.csv`` and the plots.

The Markdown report has, per scenario, the summary table of docs/conventions.md, section 5 and one
sentence wherever a method does worse than another, saying why. The sentences are
generated from the measured numbers (a rule per method and metric), never written by
hand, so they follow the results when these change.
"""

from __future__ import annotations

import csv
import json
import math
import platform
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

from bfr_qp import compiled
from bfr_qp.region import AXIS_NAMES

__all__ = ["explain", "explain_physics", "flatten", "versions", "write_report"]

_PACKAGES = ("bfr_qp", "mink", "mujoco", "qpsolvers", "numpy", "matplotlib")
_SOLVER_PACKAGES = {
    "daqp": "daqp",
    "quadprog": "quadprog",
    "proxqp": "proxsuite",
    "osqp": "osqp",
    "clarabel": "clarabel",
    "highs": "highspy",
}


def _is_rotational(axis: str) -> bool:
    """Whether a bounded coordinate of the metrics is an angle (``rx``.., or a cone's ``tilt``)."""
    return axis == "tilt" or AXIS_NAMES.index(axis) >= 3


def versions(solver: str) -> dict[str, str | None]:
    """Versions of Python, the packages that produce the numbers, and the QP solver."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for pkg in _PACKAGES:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    dist = _SOLVER_PACKAGES.get(solver, solver)
    try:
        out[f"solver ({solver})"] = metadata.version(dist)
    except metadata.PackageNotFoundError:
        out[f"solver ({solver})"] = None
    out["kernels"] = compiled.backend()  # numba-compiled or numpy (bfr_qp.compiled)
    return out


def _clean(value: Any) -> Any:
    """JSON-safe copy: non-finite floats become ``None``, tuples lists."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        return _clean(value.item())
    return value


def flatten(entry: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested metric dictionaries into ``a.b.c`` keys (for the CSV)."""
    out: dict[str, Any] = {}
    for key, value in entry.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, f"{name}."))
        elif isinstance(value, list):
            out[name] = " ".join(str(v) for v in value)
        else:
            out[name] = value
    return out


def _fmt(value: Any, spec: str = ".3g", scale: float = 1.0, none: str = "-") -> str:
    if value is None:
        return none
    if isinstance(value, float) and not math.isfinite(value):
        return "inf"
    return format(value * scale, spec)


def _joint(j: int | None) -> str:
    return "-" if j is None else f"j{j + 1}"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100.0 * x:+.0f}%"


def explain(scenario_result: dict[str, Any]) -> list[str]:
    """Sentences saying where a method does worse than another, and why.

    Generated from the numbers of one scenario (see the module docstring). Each sentence
    names the method, the metric, the figures compared and the mechanism responsible.

    Args:
        scenario_result: One entry of ``run_comparison(...)["scenarios"]``.

    Returns:
        The sentences, in method order.

    """
    methods: dict[str, Any] = scenario_result["methods"]
    sc = scenario_result["scenario"]
    kp = sc["gains"]["kp"]
    kp_max = max(kp) if isinstance(kp, list) else kp
    v_track = scenario_result.get("max_tracked_speed", 0.0)
    classic = methods.get("classic")
    lines: list[str] = []
    best_track = min(
        (
            e["tracking"]["position_max"]
            for e in methods.values()
            if e["tracking"]["position_max"] is not None
        ),
        default=None,
    )
    for m, e in methods.items():
        if not e["completed"]:
            lines.append(
                f"**{m}** stopped early ({e['error']}); its figures cover "
                f"{e['duration']:.2f} s only."
            )
        sentences = [
            _explain_bounds(m, e),
            _explain_margin(m, e, classic),
            _explain_tracking(m, e, best_track, v_track, kp_max),
            _explain_joint_limits(m, e),
            _explain_step_time(m, e, classic, scenario_result),
        ]
        lines += [s for s in sentences if s is not None]
    return lines


def _bounds_reason(m: str, e: dict[str, Any]) -> str:
    """Why method ``m`` leaves region A (the mechanism behind :func:`_explain_bounds`)."""
    b, info = e["bounds"], e["info"]
    if m == "mink-soft":
        return (
            "its FrameTask puts zero cost on the bounded axes, so nothing holds "
            "them and the posture task pushes them as far as it likes"
        )
    if m == "mink-clamp":
        rot = any(_is_rotational(a) and v["steps_outside"] for a, v in b["axes"].items())
        why = (
            "its clamped target pulls a coordinate back only after it has left A, "
            "at the task rate Kp, while the posture task keeps pushing"
        )
        if rot:
            why += (
                "; on rotation axes it also clamps mink's roll-pitch-yaw angles, "
                "not the rotation-vector coordinates that define A"
            )
        return why
    if m == "bfr-analytic":
        why = (
            "with the saturation term at its limit the eq.-12 dead zone puts the "
            "equilibrium exactly on the bound, so the per-step bias of the explicit "
            "Euler step (first-order feedforward of an accelerating path and the "
            "curvature of delta(q)) accumulates into a steady offset beyond it"
        )
        if info.get("speed_scaled_steps"):
            why += (
                f"; in {info['speed_scaled_steps']} steps the velocity was also "
                "scaled down to the joint speed limits, which slows the pull-back"
            )
        return why
    if m == "bfr-qp":
        why = (
            "its bound rows are linearised over one step (J dq <= hi - delta - "
            "d_t(delta) dt), so only the curvature of delta(q) within a step is left"
        )
        if info.get("fallback_steps"):
            why += f"; in {info['fallback_steps']} steps the QP fell back to a relaxed problem"
        return why
    return "the method has no hard bound"


def _explain_bounds(m: str, e: dict[str, Any]) -> str | None:
    """The sentence on samples outside region A, if method ``m`` has any."""
    b = e["bounds"]
    if m == "classic" or not b["steps_outside"]:
        return None
    axis = b["worst_axis"]
    unit = "mrad" if _is_rotational(axis) else "mm"
    excess = f"{b['worst_excess'] * 1e3:.3g} {unit}"
    head = (
        f"**{m}** leaves region A in {b['steps_outside']} of {e['samples']} samples "
        f"(worst r_{axis} = {b['worst_ratio']:.6g}, {excess} beyond the bound)"
    )
    from .plots import LEAVES_A_RATIO  # matplotlib: not imported with the module

    why = _bounds_reason(m, e)
    ratio = e["reductions"].get("margin_ratio")
    if b["worst_ratio"] > LEAVES_A_RATIO and ratio is not None and ratio > 1.05:
        why += (
            f"; its minimum joint margin ({ratio:.3g} times classic's) is bought with "
            "deviations that A forbids, so it is not comparable with the others'"
        )
    return f"{head}: {why}."


def _margin_reason(m: str, e: dict[str, Any], classic: dict[str, Any]) -> str:
    """Why method ``m`` ends nearer the joint limits than classic (true of that method)."""
    lower_H = e["joints"]["mean_H"] < classic["joints"]["mean_H"]
    if m == "bfr-analytic" and lower_H:
        return (
            "its secondary motion descends H, the sum of every joint's squared offset "
            "from mid-range (the same gradient as classic's), not the smallest margin; "
            "with the freedom of A it lowers H on average yet lets one joint come nearer "
            "its limit"
        )
    if m == "mink-clamp":
        return (
            "its FrameTask keeps a cost on the bounded axes with a target at the "
            "current pose, so it resists any motion along them and the small "
            "posture task cannot use the region"
        )
    if m == "mink-soft":
        return (
            "its posture task is a soft cost traded against the FrameTask, not a "
            "null-space motion, and its gain matches the law's only for a joint "
            "of median range"
        )
    if m == "bfr-qp":
        return (
            "the QP follows the weighted secondary objective only as far as the "
            "bound rows and the joint limits allow"
        )
    return "its secondary motion is weaker here"


def _explain_margin(m: str, e: dict[str, Any], classic: dict[str, Any] | None) -> str | None:
    """The sentence on joint-limit proximity worse than classic's, if any.

    It names what is worse (the minimum margin, the mean of H, or both) and says plainly
    when the other measure is better.
    """
    if classic is None or m == "classic":
        return None
    j, c = e["joints"], classic["joints"]
    red_H = e["reductions"]["mean_H_reduction"]
    worse_H = red_H is not None and red_H < -0.01
    worse_mu = j["min_margin"] < c["min_margin"] - 1e-3
    if not (worse_mu or worse_H):
        return None
    margin = (
        f"min margin {j['min_margin']:.3g} on {_joint(j['min_margin_joint'])} vs classic's "
        f"{c['min_margin']:.3g}"
    )
    mean_h = f"mean H {j['mean_H']:.4f} vs {c['mean_H']:.4f}"
    if worse_mu and worse_H:
        head = f"**{m}** comes nearer the joint limits than classic ({margin}; {mean_h})"
    elif worse_mu:
        head = (
            f"**{m}** comes nearer a joint limit than classic ({margin}), although its "
            f"mean H is lower ({mean_h})"
        )
    else:
        head = (
            f"**{m}** keeps the joints further from mid-range than classic on average "
            f"({mean_h}), although its {margin}"
        )
    return f"{head}: {_margin_reason(m, e, classic)}."


def _explain_tracking(
    m: str, e: dict[str, Any], best_track: float | None, v_track: float, kp_max: float
) -> str | None:
    """The sentence on tracking much worse than the best method's, if any."""
    pm = e["tracking"]["position_max"]
    if best_track is None or pm is None or not pm > max(10 * best_track, 1e-3):
        return None
    head = (
        f"**{m}** tracks worse (max |delta_p| = {pm * 1e3:.3g} mm on the tracked "
        f"axes vs {best_track * 1e3:.3g} mm for the best method)"
    )
    if m.startswith("mink"):
        lag = v_track / kp_max
        parts = []
        if lag >= 0.3 * pm:
            parts.append(
                "mink's FrameTask has no feedforward of the path velocity, so tracked "
                f"axes lag by about |v_d|/Kp = {lag * 1e3:.3g} mm at the peak path speed "
                f"along them ({v_track:.3g} m/s)"
            )
        if lag < 0.8 * pm:
            parts.append(
                "its costs act on the current frame's axes, not the nominal frame's; "
                "once the frame has turned or moved within (or beyond) A, part of the "
                "untracked motion lands on tracked axes"
            )
        why = "; ".join(parts)
    else:
        why = (
            "this method feeds the path velocity forward, so a lag this large points at "
            "tracked rows that lost rank (a singularity) or a target out of reach; the "
            "report does not check which (see the plots)"
        )
    return f"{head}: {why}."


def _explain_joint_limits(m: str, e: dict[str, Any]) -> str | None:
    """The sentence on samples beyond a joint limit, if any."""
    j = e["joints"]
    if not j["steps_beyond_limit"]:
        return None
    if m in ("classic", "bfr-analytic"):
        why = (
            "the law treats joint limits only through the gradient of H; nothing in "
            "it stops a joint at its limit (docs/conventions.md, section 3)"
        )
    else:
        why = "the joint-limit rows are linearised and can be overrun by a step"
    return (
        f"**{m}** drives {_joint(j['min_margin_joint'])} beyond its limit in "
        f"{j['steps_beyond_limit']} samples (worst {j['max_violation']:.3g} rad): {why}."
    )


def _step_work(m: str, scenario_result: dict[str, Any]) -> str:
    """What method ``m`` computes every step that the classic law does not (true of ``m``)."""
    if m == "bfr-qp":
        return (
            "it builds a QP every step (the task, the rows of A's bounded coordinates, "
            "joint and velocity limits) and solves it with the QP solver named above, and "
            "solves it again "
            "(up to 4 times) when the landing check finds a step ending near a bound"
        )
    if m in ("mink-soft", "mink-clamp"):
        return (
            "it solves mink's differential-IK QP (FrameTask, PostureTask, configuration "
            "and velocity limits) every step; the classic law solves no QP"
        )
    if m == "bfr-analytic":
        bounded = scenario_result["scenario"]["region"].get("bounded", {})
        if any(isinstance(v, dict) for v in bounded.values()):
            return (
                "it solves no QP (the same damped pseudo-inverses as classic, plus eqs. "
                "8-12), but A's bounds move along the path here: each step it evaluates "
                "and validates the knot bounds at t and t + dt and their rates, which "
                "the classic law, tracking every bounded axis, never needs"
            )
        return (
            "it solves no QP: besides classic's damped pseudo-inverses it evaluates "
            "region A's bounded coordinates and the dead zone and saturation of eqs. 8-12"
        )
    return "its step does more work than the classic law's"


def _explain_step_time(
    m: str, e: dict[str, Any], classic: dict[str, Any] | None, scenario_result: dict[str, Any]
) -> str | None:
    """The sentence on a step time well above classic's, if any."""
    if classic is None or m == "classic":
        return None
    ratio = e["timing"]["step_time_median"] / max(1e-12, classic["timing"]["step_time_median"])
    if not ratio > 2.0:
        return None
    return (
        f"**{m}** costs {ratio:.1f}x classic's median step time: {_step_work(m, scenario_result)}."
    )


def _ratio(value: float | None) -> str:
    """A ratio to classic's (``min mu / min mu_classic``), or "-" where undefined."""
    return "-" if value is None else f"{value:.3g}"


def _near(j: dict[str, Any]) -> str:
    """Time with some ``mu_j < 0.05``: seconds and share of the run."""
    if j.get("near_limit_time") is None:
        return "-"
    return f"{j['near_limit_time']:.3g} ({100 * j['near_limit_fraction']:.0f}%)"


def _table(scenario_result: dict[str, Any]) -> list[str]:
    rows = [
        "| method | worst bound ratio (axis) | samples outside | max \\|δp\\| [mm] | RMS \\|δp\\| [mm] "
        "| max \\|δr\\| [mrad] | min margin μ (joint) | min μ / classic's | time with μ < 0.05 [s] "
        "| mean H | mean-H reduction | samples beyond limit | peak \\|q̇\\| [rad/s] "
        "| step median [µs] | step p95 [µs] |",
        "|" + "---|" * 15,
    ]
    for m, e in scenario_result["methods"].items():
        b, tr, j, ef, ti, red = (
            e["bounds"],
            e["tracking"],
            e["joints"],
            e["effort"],
            e["timing"],
            e["reductions"],
        )
        ratio = "-" if b["worst_ratio"] is None else f"{b['worst_ratio']:.6g} ({b['worst_axis']})"
        name = m if e["completed"] else f"{m} (stopped at {e['duration']:.2f} s)"
        rows.append(
            f"| {name} | {ratio} | {b['steps_outside']} | {_fmt(tr['position_max'], '.3g', 1e3)} "
            f"| {_fmt(tr['position_rms'], '.3g', 1e3)} | {_fmt(tr['rotation_max'], '.3g', 1e3)} "
            f"| {j['min_margin']:.4f} ({_joint(j['min_margin_joint'])}) "
            f"| {_ratio(red.get('margin_ratio'))} | {_near(j)} | {j['mean_H']:.4f} "
            f"| {_pct(red['mean_H_reduction'])} "
            f"| {j['steps_beyond_limit']} | {ef['peak_speed']:.3g} "
            f"| {ti['step_time_median'] * 1e6:.0f} | {ti['step_time_p95'] * 1e6:.0f} |"
        )
    return rows


def _limits_source(sc: dict[str, Any], key: str, limited: bool) -> str:
    """Where a scenario's acceleration or jerk limits come from, for the table caption."""
    if key in sc.get("robot_limits", {}):
        return "assumed in the scenario file"
    return "published" if limited else "no published limit"


def _count(n: int | None) -> str:
    return "-" if n is None else str(n)


def _ratio_cell(use: dict[str, Any] | None) -> str:
    """``peak ratio (joint)``, or "no published limit" without limits."""
    if use is None:
        return "-"
    if not use["limited"]:
        return "no published limit"
    return f"{use['peak_ratio']:.3g} ({_joint(use['peak_ratio_joint'])})"


def _motion_table(scenario_result: dict[str, Any]) -> list[str]:
    """Acceleration and jerk of the commanded velocities (kinematic runs, from rest)."""
    sc = scenario_result["scenario"]
    entries = {m: e for m, e in scenario_result["methods"].items() if e.get("motion")}
    if not entries:
        return []
    first = next(iter(entries.values()))["motion"]
    acc_src = _limits_source(sc, "acceleration_limits", first["acceleration"]["limited"])
    jerk_src = _limits_source(sc, "jerk_limits", first["jerk"]["limited"])
    rows = [
        f"Executability of the commanded joint velocity (`bfr_qp.metrics.motion_limits`): "
        f"finite differences at dt = {sc['dt']:g} s, the arm starting at rest (the jump "
        f"to the first command counts); acceleration limits: {acc_src}; jerk limits: "
        f"{jerk_src}.",
        "",
        "| method | peak \\|q̈\\|/a_max (joint) | steps over a_max | peak \\|q̈\\| [rad/s²] "
        "| after the first step: peak \\|q̈\\|/a_max | peak \\|jerk\\|/j_max (joint) "
        "| steps over j_max | peak \\|jerk\\| [rad/s³] |",
        "|" + "---|" * 8,
    ]
    for m, e in entries.items():
        a, j = e["motion"]["acceleration"], e["motion"]["jerk"]
        later = a["later_peak_ratio"] if a["limited"] else None
        rows.append(
            f"| {m} | {_ratio_cell(a)} | {_count(a['steps_over'])} | {a['peak']:.3g} "
            f"| {_fmt(later)} | {_ratio_cell(j)} | {_count(j['steps_over'])} | {j['peak']:.3g} |"
        )
    return rows + [""]


def _dynamics_source(sc: dict[str, Any]) -> str:
    """Where the physics table's inertials and torque limits come from (true of the robot)."""
    from bfr_qp.physics import INERTIAL_NUMERIC_PREFIX
    from bfr_qp.robots import load_robot

    model = load_robot(sc["robot"]).model
    names = [model.numeric(i).name for i in range(model.nnumeric)]
    if any(n.startswith(INERTIAL_NUMERIC_PREFIX) for n in names):
        return "arm dynamics with published inertials and datasheet torque limits"
    return (
        f"the inertials and torque limits of the `{sc['robot']}` model file (chosen for "
        "the model, not a manufacturer's data)"
    )


def _physics_table(scenario_result: dict[str, Any]) -> list[str]:
    """The physics-in-the-loop table of one scenario (empty without a physics run)."""
    phys = scenario_result.get("physics")
    if not phys:
        return []
    rows = [
        f"Physics in the loop (MuJoCo, {_dynamics_source(scenario_result['scenario'])}, 1 ms "
        f"joint-velocity servo with gravity compensation; "
        f"controller period dt = {phys['dt']:g} s, measured q fed back; docs/physics.md). "
        "Bounds, tracking and joint limits over every 1 ms sample:",
        "",
        "| method | worst bound ratio (axis) | samples outside | max \\|δp\\| [mm] "
        "| min margin μ (joint) | time with μ < 0.05 [s] | samples beyond limit "
        "| 1 ms steps with a saturated torque "
        "| peak \\|τ\\|/τ_max asked (joint) | max \\|q̇ − q̇_cmd\\| [rad/s] "
        "| peak \\|q̈_cmd\\|/a_max (joint) | peak measured \\|q̈\\|/a_max |",
        "|" + "---|" * 12,
    ]
    for m, e in phys["methods"].items():
        b, tr, j, tq = e["bounds"], e["tracking"], e["joints"], e["torque"]
        ratio = "-" if b["worst_ratio"] is None else f"{b['worst_ratio']:.6g} ({b['worst_axis']})"
        name = m if e["completed"] else f"{m} (stopped at {e['duration']:.2f} s)"
        tau = (
            "no limit"
            if tq["peak_ratio"] is None
            else f"{tq['peak_ratio']:.3g} ({_joint(tq['peak_ratio_joint'])})"
        )
        meas = e["measured_acceleration"]
        meas_cell = "-" if meas is None or not meas["limited"] else f"{meas['peak_ratio']:.3g}"
        rows.append(
            f"| {name} | {ratio} | {b['steps_outside']} | {_fmt(tr['position_max'], '.3g', 1e3)} "
            f"| {j['min_margin']:.4f} ({_joint(j['min_margin_joint'])}) | {_near(j)} "
            f"| {j['steps_beyond_limit']} | {tq['saturated_steps']} | {tau} "
            f"| {e['servo']['velocity_error_max']:.3g} "
            f"| {_ratio_cell(e['command']['acceleration'])} | {meas_cell} |"
        )
    if phys["skipped"]:
        rows += ["", f"Skipped with physics: {', '.join(phys['skipped'])}."]
    return rows + [""]


def explain_physics(scenario_result: dict[str, Any]) -> list[str]:
    """Sentences on what physics in the loop changes, per method (from the numbers).

    Args:
        scenario_result: One entry of ``run_comparison(...)["scenarios"]`` with a
            ``physics`` entry.

    Returns:
        The sentences (none without physics runs).

    """
    phys = scenario_result.get("physics")
    if not phys:
        return []
    lines = []
    for m, e in phys["methods"].items():
        kin = scenario_result["methods"].get(m)
        tq, b, cmd = e["torque"], e["bounds"], e["command"]["acceleration"]
        if tq["saturated_steps"]:
            lines.append(
                f"**{m}** asks for more torque than the arm has in {tq['saturated_steps']} "
                f"1 ms steps (peak {tq['peak_ratio']:.3g} times the limit on "
                f"{_joint(tq['peak_ratio_joint'])}): its command jumps faster than the joint "
                f"can accelerate (peak commanded |q̈| = {cmd['peak']:.3g} rad/s²), so the "
                "servo falls behind it."
            )
        if kin is None or b is None or b["worst_ratio"] is None:
            continue
        kb = kin["bounds"]
        if b["steps_outside"] and not kb["steps_outside"]:
            lines.append(
                f"**{m}** holds A kinematically (worst ratio {kb['worst_ratio']:.6g}) but not "
                f"with physics in the loop (worst r_{b['worst_axis']} = {b['worst_ratio']:.6g}, "
                f"{b['steps_outside']} of {e['samples']} samples outside): the arm follows "
                f"its command with a lag (worst |q̇ - q̇_cmd| = "
                f"{e['servo']['velocity_error_max']:.3g} rad/s) and the measured q no longer "
                "matches the prediction its bound handling relies on."
            )
    return lines


def _region_text(region: dict[str, Any]) -> str:
    parts = []
    if region.get("tracked"):
        parts.append("tracked " + ", ".join(region["tracked"]))
    for axis, value in region.get("bounded", {}).items():
        unit = "m" if axis in ("x", "y", "z") else "rad"
        if isinstance(value, dict):  # bounds at path-parameter knots
            knots = ", ".join(
                f"[{lo:g}, {hi:g}] at s = {s:g}"
                for s, lo, hi in zip(value["s"], value["lo"], value["hi"])
            )
            how = value.get("interpolation", "linear")
            parts.append(f"{axis} ({unit}) {knots} ({how} in s)")
            continue
        lo, hi = value
        parts.append(f"{axis} in [{lo:g}, {hi:g}] {unit}")
    if region.get("tilt_cone") is not None:
        parts.append(f"tilt hypot(rx, ry) <= {region['tilt_cone']:g} rad (cone)")
    if region.get("free"):
        parts.append("free " + ", ".join(region["free"]))
    if region.get("rotation", "rotation_vector") != "rotation_vector":
        parts.append(f"rotation chart {region['rotation']}")
    return "; ".join(parts)


def _header(results: dict[str, Any], command: str, ver: dict[str, Any]) -> list[str]:
    """The report's title block: command, versions, solver and what the metrics are."""
    return [
        "# bfr_qp comparison report",
        "",
        f"Command: `{command}`  ",
        "Versions: " + ", ".join(f"{k} {v}" for k, v in ver.items()) + "  ",
        f"QP solver (bfr-qp, mink-soft, mink-clamp): {results['solver']}; wall time "
        f"{results['wall_time']:.1f} s with {results['jobs']} job(s).",
        "",
        "Metrics are those of docs/conventions.md, section 5 (`bfr_qp.metrics`). Joint-limit "
        "proximity is compared with the classic law on the same scenario: `min μ / classic's` "
        "above 1 and a positive mean-H reduction mean further from the limits; the time with "
        "μ < 0.05 is the time some joint spends within 5 % of its range of a limit "
        '(docs/comparison.md, "Reading the proximity measures"). Step times come from the '
        "simulation runs, the methods of a scenario interleaved step by step in one process, "
        f"with {results['jobs']} job(s) sharing the machine; they are each step's CPU time "
        "(a step another process pre-empts does not count its wait, but shared caches still "
        "show in the 95th percentiles); see `benchmark.md` for the dedicated benchmark.",
        "",
    ]


def _mark(entry: dict[str, Any] | None) -> str:
    """The summary tables' mark of a method that leaves A (†) or overshoots a bound (°)."""
    if entry is None:
        return ""
    from .plots import leaves_region

    return {"inside": "", "overshoot": " °", "leaves": " †"}[leaves_region(entry)]


def _summary_table(results: dict[str, Any], title: str, cell: Any) -> list[str]:
    """One compact table: a row per method, a column per scenario."""
    names = list(results["scenarios"])
    rows = [title, "", "| method | " + " | ".join(names) + " |", "|" + "---|" * (len(names) + 1)]
    for m in results["methods"]:
        cells = []
        for name in names:
            e = results["scenarios"][name]["methods"].get(m)
            cells.append("-" if e is None else cell(e) + _mark(e))
        rows.append(f"| {m} | " + " | ".join(cells) + " |")
    return rows + [""]


def _clips_note(results: dict[str, Any]) -> list[str]:
    """Where the clips are: embedded per scenario, or how to get them."""
    clips = results.get("clips")
    if clips is None:
        return [
            "Clips: none in this report (made with `--no-video` or `--no-plots`). "
            "`make report`, or `bfr-qp compare` without these options, renders one clip "
            "per scenario (the "
            "methods side by side, with the arm, the nominal path, the tool frame and "
            "region A drawn) and embeds it in its section.",
            "",
        ]
    if not clips:
        return ["Clips: requested, but none could be rendered (see the warning on stderr).", ""]
    return [
        "Clips: one per scenario in its section (`clips/`), the methods side by side; "
        "region A is drawn at the current nominal pose (box, tilt cone, spin fan), with "
        "the nominal path (yellow) and the tool frame (x red, y green, z blue).",
        "",
    ]


def _summary_section(results: dict[str, Any], summary_png: str) -> list[str]:
    """The summary: the figure, how to read it, the proximity measures per method, clips."""
    md = [
        "## Summary",
        "",
        f"![summary]({summary_png})",
        "",
        "The figure and the tables below cover the kinematic runs. A method marked † (drawn "
        "pale and hatched in the figure) leaves region A, beyond a bound by more than 1 % of "
        "it: its joint margins are bought with deviations that A forbids and are not "
        "comparable with those of the methods that hold A. ° marks a method that overshoots "
        "a bound by at most 1 % (dotted in the figure). The Pareto plot shows both at once: "
        "left of the dashed line is inside A, up is further from the joint limits than "
        "classic.",
        "",
    ]
    md += _summary_table(
        results,
        "Minimum joint margin over classic's (`min μ / classic's`; above 1: further from the "
        "limits):",
        lambda e: _ratio(e["reductions"].get("margin_ratio")),
    )
    md += _summary_table(
        results,
        "Share of the run with some joint within 5 % of a limit (μ < 0.05):",
        lambda e: f"{100 * e['joints']['near_limit_fraction']:.0f}%",
    )
    md += _summary_table(
        results, "Mean H (lower: nearer mid-range):", lambda e: f"{e['joints']['mean_H']:.4f}"
    )
    return md + _clips_note(results)


def _scenario_doc(res: dict[str, Any]) -> dict[str, Any]:
    """The ``results.json`` entry of one scenario."""
    return {
        "scenario": res["scenario"],
        "run_duration": res["run_duration"],
        "max_nominal_speed": res["max_nominal_speed"],
        "max_tracked_speed": res["max_tracked_speed"],
        "skipped": res["skipped"],
        "plots": res["plots"],
        "methods": res["methods"],
        "physics": res.get("physics"),
        "explanations": explain(res),
        "physics_explanations": explain_physics(res),
        "wall_time_s": res["wall_time"],
    }


def _csv_rows(name: str, res: dict[str, Any]) -> list[dict[str, Any]]:
    """One flattened ``results.csv`` row per method of one scenario."""
    rows = []
    for m, e in res["methods"].items():
        row = {"scenario": name, "method": m}
        row.update(flatten({k: v for k, v in e.items() if k != "info"}))
        row["info.fallback_steps"] = e["info"].get("fallback_steps")
        row["info.speed_scaled_steps"] = e["info"].get("speed_scaled_steps")
        row["info.saturated_steps"] = e["info"].get("saturated_steps")
        phys = (res.get("physics") or {}).get("methods", {}).get(m)
        if phys is not None:
            row.update(flatten(phys, "physics."))
        rows.append(row)
    return rows


def _classic_check(res: dict[str, Any]) -> list[str]:
    """The sentence comparing classic's measured minimum margin with the scenario's note."""
    sc, classic = res["scenario"], res["methods"].get("classic")
    if classic is None:
        return []
    cj = classic["joints"]
    check = (
        f"Measured here: classic's minimum margin is {cj['min_margin']:.4f} on "
        f"{_joint(cj['min_margin_joint'])}"
    )
    if sc.get("classic_min_margin") is not None and res["run_duration"] == sc["duration"]:
        stated = sc["classic_min_margin"]
        agree = abs(stated - cj["min_margin"]) <= 0.002 and (
            sc.get("classic_joint") in (None, cj["min_margin_joint"])
        )
        check += (
            f" (the scenario states {stated:.4f} on "
            f"{_joint(sc.get('classic_joint'))}: "
            f"{'agrees' if agree else 'DIFFERS'})"
        )
    return [check + ".", ""]


def _clip_lines(name: str, clip: str | None) -> list[str]:
    """The lines embedding the scenario's clip (path relative to the report), if any."""
    if not clip:
        return []
    from .animation import clips_markdown

    return clips_markdown({name: clip}, name)


def _scenario_markdown(
    name: str, res: dict[str, Any], sentences: list[str], clip: str | None = None
) -> list[str]:
    """The report section of one scenario: description, tables, sentences and plots."""
    sc = res["scenario"]
    md = [
        f"## {name}: {sc['title']}",
        "",
        f"Task: {sc['task']}. Robot `{sc['robot']}`, frame `{sc['frame']}`, "
        f"{res['run_duration']:g} s at dt = {sc['dt']:g} s, Kp = {sc['gains']['kp']}, "
        f"kn = {sc['gains']['kn']}; peak path speed {res['max_nominal_speed']:.3g} m/s.  ",
        f"Region A: {_region_text(sc['region'])}.  ",
        f"Scenario note: {sc['note']}",
        "",
    ]
    md += _clip_lines(name, clip)
    md += _classic_check(res)
    if res["skipped"]:
        md += [f"Skipped: {', '.join(f'{k} ({v})' for k, v in res['skipped'].items())}.", ""]
    md += _table(res) + [""]
    md += _motion_table(res) + _physics_table(res)
    from .clearance_report import clearance_section  # matplotlib, like plots

    md += clearance_section(name, res)
    physics_sentences = explain_physics(res)
    if physics_sentences:
        md += ["With physics in the loop:", ""] + [f"- {s}" for s in physics_sentences] + [""]
    if sentences:
        md += ["Where a method does worse:", ""] + [f"- {s}" for s in sentences] + [""]
    for key in ("bounds", "margin", "acceleration"):
        if key in res["plots"]:
            md += [f"![{name} {key}]({res['plots'][key]})", ""]
    return md


def _write_csv(path: Path, csv_rows: list[dict[str, Any]]) -> None:
    """Write the rows with the union of their keys as columns, in first-seen order."""
    keys: list[str] = []
    for row in csv_rows:
        for k in row:
            if k not in keys:
                keys.append(k)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        for row in csv_rows:
            writer.writerow({k: _clean(row.get(k)) for k in keys})


def write_report(results: dict[str, Any], output: Path, command: str) -> dict[str, Path]:
    """Write ``report.md``, ``results.json``, ``results.csv`` and ``summary.png``.

    Args:
        results: Result of :func:`bfr_qp.harness.runner.run_comparison` (plots of the
            scenarios already drawn into ``output``), with ``"clips"``: scenario -> clip
            path relative to ``output`` (:func:`bfr_qp.harness.animation.render_report_clips`),
            ``{}`` if they were asked for but could not be rendered, absent or ``None``
            without clips (``--no-video``).
        output: Report folder.
        command: The command line that produced the results (recorded verbatim).

    Returns:
        Paths of the files written.

    """
    from .plots import plot_summary

    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    ver = versions(results["solver"])
    summary_png = plot_summary(results, output)
    doc = {
        "command": command,
        "versions": ver,
        "platform": platform.platform(),
        "solver": results["solver"],
        "methods": results["methods"],
        "duration_override": results["duration_override"],
        "physics": results.get("physics", False),
        "jobs": results["jobs"],
        "wall_time_s": results["wall_time"],
        "clips": results.get("clips"),
        "scenarios": {},
    }
    csv_rows = []
    md = _header(results, command, ver) + _summary_section(results, summary_png)
    for name, res in results["scenarios"].items():
        clip = (results.get("clips") or {}).get(name)
        doc["scenarios"][name] = {**_scenario_doc(res), "clip": clip}
        csv_rows += _csv_rows(name, res)
        md += _scenario_markdown(name, res, doc["scenarios"][name]["explanations"], clip)
    (output / "report.md").write_text("\n".join(md), encoding="utf-8")
    bench = output / "benchmark.json"
    if bench.is_file():
        from .benchmark_table import attach_to_report

        attach_to_report(json.loads(bench.read_text(encoding="utf-8")), output)
    (output / "results.json").write_text(
        json.dumps(_clean(doc), indent=1, sort_keys=False), encoding="utf-8"
    )
    _write_csv(output / "results.csv", csv_rows)
    return {
        "report": output / "report.md",
        "json": output / "results.json",
        "csv": output / "results.csv",
        "summary": output / summary_png,
    }


def command_line() -> str:
    """The current process's command line, for the report."""
    return " ".join([Path(sys.argv[0]).name] + sys.argv[1:])
