"""The comparison harness end to end, checked against the metric definitions (docs/conventions.md, section 5)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bfr_qp import compiled
from bfr_qp.harness.benchmark import ACCEL_OFF, run_closed_loop
from bfr_qp.harness.cli import main_compare
from bfr_qp.harness.methods import available_methods, build_method, get_method
from bfr_qp.harness.scenarios import available_scenarios, load_scenario
from bfr_qp.simulation import simulate

SCENARIO = "panda_spray"
DURATION = 0.2
ROOT = Path(__file__).resolve().parents[1]

METHODS = available_methods()


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    methods = available_methods()
    rc = main_compare(
        [
            "--scenarios",
            SCENARIO,
            "--methods",
            *methods,
            "--duration",
            str(DURATION),
            "--output",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0
    return out, json.loads((out / "results.json").read_text())


def reference_metrics(method: str) -> dict:
    """The definitions of docs/conventions.md, section 5, recomputed here from a plain simulate() run."""
    sc = load_scenario(SCENARIO)
    robot, path, region = sc.build()
    ctrl = get_method(method).factory(robot, path, region, sc.gains, "daqp")
    traj = simulate(ctrl, sc.start, sc.dt, DURATION)
    b = region.bounds()
    out: dict = {"bounds": {}, "n": len(traj.t)}
    for i in region.bounded:
        d = traj.delta[:, i]
        r = np.where(d >= 0, d / b.hi[i], d / b.lo[i])
        out["bounds"][i] = (r.max(), int(np.sum(r > 1 + 1e-6)))
    tracked_p = [i for i in region.tracked if i < 3]
    norm = np.linalg.norm(traj.delta[:, tracked_p], axis=1)
    out["pmax"], out["prms"] = norm.max(), np.sqrt(np.mean(norm**2))
    lower, upper = robot.lower, robot.upper
    width = upper - lower
    mu = np.minimum(traj.q - lower, upper - traj.q) / width
    out["min_mu"] = mu.min()
    out["mean_H"] = np.mean(np.sum(((traj.q - (upper + lower) / 2) / width) ** 2, axis=1))
    out["beyond"] = int(np.sum(np.any((traj.q < lower) | (traj.q > upper), axis=1)))
    out["peak"] = np.abs(traj.qdot[:-1]).max()
    return out


def test_report_files(report):
    out, doc = report
    for name in (
        "report.md",
        "results.json",
        "results.csv",
        "summary.png",
        f"{SCENARIO}_bounds.png",
        f"{SCENARIO}_margin.png",
    ):
        assert (out / name).is_file(), name
    for pkg in ("bfr_qp", "mink", "mujoco", "qpsolvers", "python"):
        assert doc["versions"][pkg]
    assert "solver (daqp)" in doc["versions"]
    assert "--duration" in doc["command"]
    text = (out / "report.md").read_text()
    assert SCENARIO in text and "| classic |" in text


@pytest.mark.parametrize("method", METHODS)
def test_results_match_metric_definitions(report, method):
    _, doc = report
    entry = doc["scenarios"][SCENARIO]["methods"][method]
    ref = reference_metrics(method)
    assert entry["completed"] and entry["samples"] == ref["n"]
    from bfr_qp.region import AXIS_NAMES

    for i, (rmax, outside) in ref["bounds"].items():
        axis = entry["bounds"]["axes"][AXIS_NAMES[i]]
        assert axis["max_ratio"] == pytest.approx(rmax, rel=1e-9, abs=1e-12)
        assert axis["steps_outside"] == outside
    assert entry["tracking"]["position_max"] == pytest.approx(ref["pmax"], rel=1e-9, abs=1e-15)
    assert entry["tracking"]["position_rms"] == pytest.approx(ref["prms"], rel=1e-9, abs=1e-15)
    assert entry["joints"]["min_margin"] == pytest.approx(ref["min_mu"], rel=1e-9)
    assert entry["joints"]["mean_H"] == pytest.approx(ref["mean_H"], rel=1e-9)
    assert entry["joints"]["steps_beyond_limit"] == ref["beyond"]
    assert entry["effort"]["peak_speed"] == pytest.approx(ref["peak"], rel=1e-9)
    assert entry["timing"]["step_time_median"] > 0
    classic = doc["scenarios"][SCENARIO]["methods"]["classic"]["joints"]
    expect = 1 - entry["joints"]["mean_H"] / classic["mean_H"]
    assert entry["reductions"]["mean_H_reduction"] == pytest.approx(expect, rel=1e-9, abs=1e-12)
    expect = 1 - (0.5 - entry["joints"]["min_margin"]) / (0.5 - classic["min_margin"])
    assert entry["reductions"]["margin_reduction"] == pytest.approx(expect, rel=1e-9, abs=1e-12)


def test_parallel_run_is_deterministic(tmp_path, report):
    _, doc = report
    names = [SCENARIO, available_scenarios()[0]]
    rc = main_compare(
        [
            "--scenarios",
            *names,
            "--methods",
            "classic",
            "bfr-analytic",
            "--duration",
            str(DURATION),
            "--output",
            str(tmp_path),
            "--jobs",
            "2",
            "--quiet",
            "--no-plots",
        ]
    )
    assert rc == 0
    par = json.loads((tmp_path / "results.json").read_text())
    for m in ("classic", "bfr-analytic"):
        a = par["scenarios"][SCENARIO]["methods"][m]
        b = doc["scenarios"][SCENARIO]["methods"][m]
        for key in ("bounds", "tracking", "joints", "effort"):
            assert a[key] == b[key]


def _run(*args):
    env = dict(os.environ)
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, cwd=ROOT, env=env, timeout=120
    )


def test_unknown_scenario_exits_nonzero_listing_valid_ones():
    proc = _run("-m", "comparisons", "--scenarios", "no_such_scenario", "--quiet")
    assert proc.returncode != 0
    assert "no_such_scenario" in proc.stderr
    for name in available_scenarios():
        assert name in proc.stderr


def test_unknown_method_exits_nonzero_listing_valid_ones():
    proc = _run("-m", "bfr_qp.harness.cli", "compare", "--methods", "magic", "--quiet")
    assert proc.returncode != 0
    for name in available_methods():
        assert name in proc.stderr


def test_list():
    proc = _run("-m", "comparisons", "--list")
    assert proc.returncode == 0
    for name in available_scenarios() + available_methods():
        assert name in proc.stdout
    # Each section's second column starts at one place, whatever the longest name (a name
    # as long as its column used to push its line out of line).
    lines = proc.stdout.splitlines()
    split = lines.index("methods:")
    sections = ((lines[1:split], available_scenarios()), (lines[split + 1 :], available_methods()))
    for section, names in sections:
        assert [line.split()[0] for line in section] == names
        assert len({_second_column(line) for line in section}) == 1, section


def _second_column(line: str) -> int:
    """Where the second field of a ``--list`` line (after two spaces and a name) starts."""
    end = 2 + len(line[2:].split()[0])
    return end + len(line[end:]) - len(line[end:].lstrip())


BROKEN_QP = """
import sys
sys.modules["bfr_qp.qp"] = None  # any import of bfr_qp.qp now raises ImportError
from bfr_qp.harness.benchmark import ACCEL_OFF
from bfr_qp.harness.cli import main_compare
sys.exit(main_compare(sys.argv[1:]))
"""


def test_unimportable_method_fails_instead_of_being_dropped(tmp_path):
    args = ["--scenarios", "planar3_polish", "--duration", "0.01", "--quiet", "--no-plots"]
    proc = _run("-c", BROKEN_QP, *args, "--output", str(tmp_path / "out"))
    assert proc.returncode == 1, proc.stderr
    assert "'bfr-qp' is unavailable" in proc.stderr and "bfr_qp.qp" in proc.stderr
    assert not (tmp_path / "out" / "report.md").exists()
    proc = _run("-c", BROKEN_QP, "--list")
    assert proc.returncode == 1 and "unavailable" in proc.stdout


def test_method_that_cannot_be_built_raises(monkeypatch):
    from bfr_qp.exceptions import MethodUnavailableError
    from bfr_qp.harness import methods as registry

    def factory(*args):
        raise ValueError("no such gain")

    broken = registry.Method("classic", "broken", factory, False, "bfr_qp.law")
    monkeypatch.setitem(registry.METHODS, "classic", broken)
    sc = load_scenario("planar3_polish")
    robot, path, region = sc.build()
    with pytest.raises(MethodUnavailableError, match="'classic' could not be built.*no such gain"):
        registry.build_method("classic", robot, path, region, sc.gains, "daqp")


def test_installed_command_runs_from_any_directory(tmp_path):
    """``python -m bfr_qp.harness`` from an empty folder writes ./bfr_qp_report there."""
    env = dict(os.environ)
    proc = subprocess.run(
        [sys.executable, "-m", "bfr_qp.harness", "compare", "--scenarios", "planar3_polish"]
        + ["--methods", "classic", "--duration", "0.05", "--quiet", "--no-plots"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "bfr_qp_report" / "report.md").is_file()
    assert (tmp_path / "bfr_qp_report" / "results.json").is_file()


def test_benchmark_profile_names_no_machine_path(tmp_path):
    import numpy

    from bfr_qp.harness.benchmark import relative_paths

    root = str(Path(numpy.__file__).resolve().parents[1])
    assert relative_paths(f"1 0.1 {root}/numpy/linalg/_linalg.py:12(f)").endswith(
        " numpy/linalg/_linalg.py:12(f)"
    )
    assert relative_paths(f"{ROOT}/bfr_qp/law.py:3(step)") == "bfr_qp/law.py:3(step)"
    proc = _run(
        "-m",
        "bfr_qp.harness",
        "benchmark",
        "--scenario",
        "planar3_polish",
        "--states",
        "5",
        "--rounds",
        "1",
        "--solvers",
        "daqp",
        "--closed-loop",
        "0.05",
        "--output",
        str(tmp_path),
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "benchmark.json").read_text())
    for key, module in (("profile_bfr_analytic", "bfr_qp/law.py"), ("profile_bfr_qp", "bfr_qp/qp")):
        profile = doc[key]
        assert module in profile
        for line in profile.splitlines():
            assert " /" not in line, line
    assert set(doc["entries"]) >= {"plain-mink", "bfr-analytic", "bfr-qp[daqp]", ACCEL_OFF}
    # The targets, each printed as met / not met in words.
    targets = {n: e["target"] for n, e in doc["entries"].items() if e["target"] is not None}
    assert targets == {"classic": 0.45, "bfr-analytic": 0.45, "bfr-qp[daqp]": 0.55, ACCEL_OFF: 0.45}
    for n in targets:
        line = next(ln for ln in proc.stdout.splitlines() if ln.startswith(n + " "))
        assert "target <= " in line and ("x plain mink: met" in line or ": not met (" in line)
    closed = doc["closed_loop"]
    assert set(closed["scenarios"]) == set(available_scenarios())
    assert closed["targets"] == {"ratio_to_classic": 1.0, "p99_over_median": 3.0}
    for row in closed["scenarios"].values():  # the QP's own extra work, beside the ratio
        extra = row["bfr_qp_median_s"] - row["classic_median_s"]
        assert row["extra_over_classic_s"] == pytest.approx(extra, rel=1e-12, abs=1e-15)
        median = row["classic_median_s"] * row["ratio_to_classic"]
        assert row["bfr_qp_median_s"] == pytest.approx(median, rel=1e-12)
        # Plain mink ran in a lockstep of its own with the QP: the ratio is of that run.
        assert 0.0 < row["plain_mink_median_s"] < 1.0
        assert 0.0 < row["bfr_qp_beside_plain_mink_median_s"] < 1.0
        median = row["plain_mink_median_s"] * row["ratio_to_plain_mink"]
        assert row["bfr_qp_beside_plain_mink_median_s"] == pytest.approx(median, rel=1e-12)
        assert 1.0 <= row["bfr_qp_solves_per_step"] <= 5.0
    md = (tmp_path / "benchmark.md").read_text()
    assert "| bfr-qp - classic [µs] |" in md and "| bfr-qp / plain mink |" in md
    assert "| bfr-qp solves per step |" in md
    assert "bfr-qp / classic: target <= 1 x classic: " in proc.stdout
    assert "bfr-qp p99 / median: target <= 3 x median: " in proc.stdout
    # What ran the kernels (bfr_qp.compiled) is on record: numba in CI (the fast extra).
    assert doc["kernels"] == compiled.backend() == doc["versions"]["kernels"]
    assert f"kernels: {doc['kernels']}" in proc.stdout
    assert (
        f"Kernels (`bfr_qp.compiled`): {doc['kernels']}" in (tmp_path / "benchmark.md").read_text()
    )


def test_closed_loop_counts_the_qps_solves():
    """``bfr_qp_solves_per_step`` is the mean of the QP's ``info["solves"]`` on its run."""
    name = "iiwa14_weld_narrowing"
    row = run_closed_loop(0.5, [name])["scenarios"][name]
    sc = load_scenario(name)
    robot, path, region = sc.build()
    qp = build_method("bfr-qp", robot, path, region, sc.gains, "daqp")
    q, solves = np.array(sc.start, dtype=float), []
    for k in range(row["steps"]):  # the closed loop's Euler run (bfr_qp.simulate's)
        step = qp.step(q, min(k * sc.dt, path.duration), sc.dt)
        solves.append(step.info["solves"])
        q = q + step.qdot * sc.dt
    assert row["bfr_qp_solves_per_step"] == pytest.approx(np.mean(solves), rel=1e-12)
    assert row["bfr_qp_solves_per_step"] > 1.1  # a held bound: the landing check re-solves


@pytest.mark.parametrize("option", ["--states", "--rounds"])
@pytest.mark.parametrize("value", ["0", "-3", "two"])
def test_benchmark_refuses_empty_sizes(option, value):
    proc = _run("-m", "bfr_qp.harness", "benchmark", option, value, "--no-profile")
    assert proc.returncode == 2
    assert f"argument {option}: must be an integer >= 1" in proc.stderr
    assert "nan" not in proc.stdout.lower()


def test_run_benchmark_refuses_zero_states():
    from bfr_qp.exceptions import InvalidParameterError
    from bfr_qp.harness.benchmark import run_benchmark

    with pytest.raises(InvalidParameterError, match="states must be an integer >= 1"):
        run_benchmark("planar3_polish", states=0)


def test_target_words():
    from bfr_qp.harness.benchmark_table import target_words

    assert target_words(0.31, 0.45) == "target <= 0.45 x plain mink: met"
    assert target_words(0.62, 0.45) == "target <= 0.45 x plain mink: not met (0.62)"
    assert target_words(0.62, None) == "-"


def test_closed_loop_times_plain_mink_on_its_own_run():
    """Plain mink in the closed loop: one timed step per sample, its own trajectory."""
    from bfr_qp.harness.benchmark import PlainMink, _LoopedPlainMink
    from bfr_qp.harness.runner import simulate_interleaved

    sc = load_scenario("planar3_polish")
    robot, path, region = sc.build()
    looped = _LoopedPlainMink(PlainMink(robot, path, sc.gains["kp"]), robot, path, region, sc)
    alone = PlainMink(robot, path, sc.gains["kp"])
    runs = simulate_interleaved({"plain-mink": looped}, sc.start, sc.dt, 0.1)
    traj, error = runs["plain-mink"]
    assert error is None
    assert len(looped.times) == traj.t.size and min(looped.times) > 0.0
    q = np.array(sc.start, dtype=float)  # the same Euler loop, plain mink alone
    for k in range(traj.t.size):
        np.testing.assert_allclose(traj.q[k], q, rtol=0, atol=1e-12)
        q = q + alone.step(q, float(traj.t[k]), sc.dt) * sc.dt


def test_step_times_are_cpu_time_not_waiting():
    """A step that waits (pre-empted, or here asleep) does not count the wait."""
    import time

    from bfr_qp.harness.runner import simulate_interleaved

    sc = load_scenario("planar3_polish")
    robot, path, region = sc.build()
    classic = build_method("classic", robot, path, region, sc.gains, "daqp")

    class Sleepy:
        def __init__(self, inner):
            self.robot, self.path, self.region, self.inner = robot, path, region, inner

        def step(self, q, t, dt):
            time.sleep(0.005)  # 5 ms of waiting, no CPU
            return self.inner.step(q, t, dt)

    sleepy = Sleepy(build_method("classic", robot, path, region, sc.gains, "daqp"))
    runs = simulate_interleaved({"classic": classic, "sleepy": sleepy}, sc.start, sc.dt, 0.04)
    awake, asleep = runs["classic"][0].step_time, runs["sleepy"][0].step_time
    assert np.array_equal(runs["classic"][0].q, runs["sleepy"][0].q)  # the same steps
    # Wall-clock times would be above the 5 ms of sleep; CPU times are classic's own.
    assert np.median(asleep) < 0.002
    assert np.median(awake) < 0.002
