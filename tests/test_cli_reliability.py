"""The compare command under Ctrl-C, failures, concurrent runs and bad output folders.

Issue 12, items 2, 3, 7 and 8 (docs/robustness.md, sections 7-9). The Ctrl-C test runs
``bfr-qp compare --jobs 2`` in a subprocess and sends SIGINT at several moments; the
issue asks for an exit within 2 s: the test allows 10 s (a loaded machine) and prints
the worst time it measured in the terminal summary (``worst ctrl-c exit s``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from bfr_qp.harness import cli, report_folder
from bfr_qp.harness.report_folder import OutputFolderError, ReportFolder

FAST = ["--scenarios", "planar3_polish", "--duration", "0.1", "--quiet", "--no-video"]


def _compare(*argv: str) -> tuple[int, list[str], str]:
    """``bfr-qp compare ...`` in this process: status, stderr lines, stdout."""
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main(["compare", *argv])
    return status, err.getvalue().strip().splitlines(), out.getvalue()


def _old_report(folder: Path) -> dict[str, str]:
    """A previous report: its files and their contents."""
    folder.mkdir(parents=True)
    files = {"report.md": "# old report\n", "results.json": '{"old": true}\n', "a.png": "png"}
    for name, text in files.items():
        (folder / name).write_text(text, encoding="utf-8")
    return files


def _contents(folder: Path) -> dict[str, str]:
    return {p.name: p.read_text(encoding="utf-8") for p in folder.iterdir()}


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


# ------------------------------------------------------------------ Ctrl-C (item 2)
def _workers(proc: psutil.Process) -> list[psutil.Process]:
    """The worker processes of ``proc`` (not multiprocessing's resource tracker)."""
    out = []
    for child in proc.children(recursive=True):
        try:
            if "resource_tracker" not in " ".join(child.cmdline()):
                out.append(child)
        except psutil.Error:  # gone meanwhile
            pass
    return out


def _default_sigint() -> None:
    """In the child before exec: SIGINT as at a terminal.

    A test run started in the background by a shell without job control (``make check &``)
    inherits SIGINT ignored, and Python keeps an inherited SIG_IGN.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


# (seconds after both workers are up, further SIGINTs after the first, to the group)
MOMENTS = [
    (0.0, (), False),
    (1.0, (), False),
    (2.5, (0.05, 0.1), False),
    (0.0, (), True),  # to the group while the workers still import
    (1.5, (0.2,), True),
]


@pytest.mark.parametrize(("delay", "again", "group"), MOMENTS)
def test_ctrl_c_ends_compare_and_its_workers(delay, again, group, tmp_path, property_stats):
    target = tmp_path / "report"
    old = _old_report(target)
    argv = [sys.executable, "-m", "bfr_qp.harness", "compare", "--jobs", "2", "--physics"]
    argv += ["--scenarios", "panda_spray", "iiwa14_weld", "--output", str(target), "--no-video"]
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        preexec_fn=_default_sigint,
    )
    main = psutil.Process(proc.pid)
    began = time.monotonic()
    while len(_workers(main)) < 2 and proc.poll() is None and time.monotonic() - began < 120:
        time.sleep(0.05)
    assert proc.poll() is None and len(_workers(main)) >= 2
    time.sleep(delay)
    children = main.children(recursive=True)  # the workers and multiprocessing's tracker
    sent = time.monotonic()
    if group:  # as a terminal's Ctrl-C does: the whole process group
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGINT)
    for pause in again:
        time.sleep(pause)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    elapsed = time.monotonic() - sent
    _, alive = psutil.wait_procs(children, timeout=5)
    property_stats.count("ctrl-c runs")
    property_stats.record("ctrl-c exit s", elapsed)
    assert proc.returncode == 130, err.decode()
    # "interrupted" is the main process's last word; on a loaded machine a process being
    # torn down has once in about 25 runs added a line after it (docs/robustness.md, 7)
    assert "interrupted" in err.decode().strip().splitlines(), err.decode()
    assert alive == []
    assert elapsed < 10.0  # the 2 s, with room for a loaded machine
    assert _contents(target) == old  # the previous report is whole
    assert _leftovers(tmp_path) == []  # no staging folder, no lock file


def test_ctrl_c_in_this_process_returns_130_and_keeps_the_old_report(tmp_path, monkeypatch):
    target = tmp_path / "report"
    old = _old_report(target)
    from bfr_qp.harness import runner

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "run_comparison", interrupted)
    status, err, _ = _compare(*FAST, "--output", str(target))
    assert status == 130 and err == ["interrupted"]
    assert _contents(target) == old and _leftovers(tmp_path) == []


# ------------------------------------------------------------------ reports (item 3)
def test_report_replaces_the_old_one_whole_and_keeps_the_benchmark(tmp_path):
    target = tmp_path / "report"
    _old_report(target)
    reference = Path(report_folder.__file__).resolve().parents[2] / "comparisons/reports/reference"
    bench = (reference / "benchmark.json").read_text(encoding="utf-8")
    (target / "benchmark.json").write_text(bench, encoding="utf-8")
    status, err, out = _compare(*FAST, "--output", str(target))
    assert status == 0, err
    names = {p.name for p in target.iterdir()}
    assert "a.png" not in names  # nothing of the old report is left but the benchmark
    assert {"report.md", "results.json", "results.csv", "benchmark.json"} <= names
    assert "planar3_polish" in json.loads((target / "results.json").read_text())["scenarios"]
    assert (target / "benchmark.json").read_text(encoding="utf-8") == bench
    assert "ratio to plain mink" in (target / "report.md").read_text(encoding="utf-8")
    assert f"report: {target / 'report.md'}" in out  # the final path, not the staging one
    assert _leftovers(tmp_path) == []


def test_a_failing_run_leaves_the_old_report_whole(tmp_path, monkeypatch):
    target = tmp_path / "report"
    old = _old_report(target)
    from bfr_qp.harness import report

    def broken(results, output, command):
        (Path(output) / "report.md").write_text("half", encoding="utf-8")
        raise OSError("disk full")

    monkeypatch.setattr(report, "write_report", broken)
    with pytest.raises(OSError, match="disk full"):
        _compare(*FAST, "--output", str(target))
    assert _contents(target) == old and _leftovers(tmp_path) == []


def test_a_second_run_into_a_folder_in_use_is_refused(tmp_path):
    target = tmp_path / "report"
    with ReportFolder(target):
        status, err, _ = _compare(*FAST, "--output", str(target))
        assert status == 2 and len(err) == 1
        assert "is in use by another bfr-qp run" in err[0] and f"pid {os.getpid()}" in err[0]
    status, err, _ = _compare(*FAST, "--output", str(target))  # released: runs
    assert status == 0, err


def test_a_second_process_is_refused_while_the_first_runs(tmp_path):
    target = tmp_path / "report"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from bfr_qp.harness.report_folder import ReportFolder\n"
            f"with ReportFolder({str(target)!r}):\n    print('held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
    )
    try:
        assert holder.stdout.readline().strip() == b"held"
        with pytest.raises(
            OutputFolderError, match=f"in use by another bfr-qp run \\(pid {holder.pid}"
        ):
            ReportFolder(target).__enter__()
    finally:
        holder.kill()
        holder.wait()
    with ReportFolder(target) as staging:  # a killed holder's lock is gone with it
        assert staging.is_dir() and staging.parent == tmp_path


def test_a_killed_run_leaves_nothing_that_blocks_the_next(tmp_path):
    stale = tmp_path / ".report.partial-999999"
    stale.mkdir()
    (stale / "report.md").write_text("half", encoding="utf-8")
    (tmp_path / ".report.lock").write_text("999999\n", encoding="utf-8")  # not locked
    status, err, _ = _compare(*FAST, "--output", str(tmp_path / "report"))
    assert status == 0, err
    assert _leftovers(tmp_path) == []


# ------------------------------------------------------------------ output folder (item 7)
def test_output_folder_problems_exit_2_before_anything_runs(tmp_path, monkeypatch):
    from bfr_qp.harness import runner

    def must_not_run(*args, **kwargs):
        raise AssertionError("computed before the output folder was checked")

    monkeypatch.setattr(runner, "run_comparison", must_not_run)
    afile = tmp_path / "afile"
    afile.write_text("x", encoding="utf-8")
    read_only = tmp_path / "ro"
    read_only.mkdir()
    (read_only / "results.json").write_text("{}", encoding="utf-8")
    read_only.chmod(0o555)
    stranger = tmp_path / "mine"
    stranger.mkdir()
    (stranger / "thesis.tex").write_text("x", encoding="utf-8")
    cases = [
        (afile, "is a file, not a folder"),
        (afile / "sub", "cannot create its parent"),
        (read_only, "is read-only"),
        (read_only / "sub", "its parent folder is read-only"),
        (stranger, "holds files but no bfr-qp report"),
    ]
    try:
        for folder, message in cases:
            status, err, _ = _compare(*FAST, "--output", str(folder))
            assert status == 2 and len(err) == 1, (folder, err)
            assert err[0].startswith("error: --output ") and message in err[0], err
    finally:
        read_only.chmod(0o755)
    assert (stranger / "thesis.tex").is_file() and _leftovers(tmp_path) == []


def test_the_current_directory_is_never_replaced(tmp_path, monkeypatch):
    (tmp_path / "results.json").write_text("{}", encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    status, err, _ = _compare(*FAST, "--output", ".")
    assert status == 2 and "contains the current directory" in err[0]


def test_duration_shorter_than_one_step_exits_2(tmp_path):
    status, err, _ = _compare(*FAST[:2], "--duration", "0.001", "--output", str(tmp_path / "r"))
    assert status == 2 and len(err) == 1
    assert "--duration 0.001 s is shorter than one step of scenario 'planar3_polish'" in err[0]
    status, err, _ = _compare(*FAST[:2], "--duration", "nan", "--output", str(tmp_path / "r"))
    assert status == 2 and err == ["error: --duration must be > 0"]


def test_list_into_a_closed_pipe_has_no_traceback():
    argv = [sys.executable, "-m", "bfr_qp.harness", "compare", "--list"]
    shell = subprocess.run(
        " ".join(argv) + " | head -1", shell=True, capture_output=True, text=True, timeout=120
    )
    assert shell.stdout.strip() == "scenarios:"
    assert shell.stderr == ""  # no BrokenPipeError, no "Exception ignored"


# ------------------------------------------------------------------ progress (item 8)
def test_progress_in_a_log_has_no_carriage_returns(tmp_path):
    argv = [sys.executable, "-m", "bfr_qp.harness", "compare", *FAST[:4], "--no-video"]
    run = subprocess.run([*argv, "--output", str(tmp_path / "r")], capture_output=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert b"\r" not in run.stderr
    assert run.stderr.decode().splitlines() == [
        line for line in run.stderr.decode().splitlines() if "done" in line
    ]
    assert b"[1/1] planar3_polish done" in run.stderr


def test_progress_on_a_terminal_redraws_one_line():
    import io

    from bfr_qp.harness.runner import _ProgressBar

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    term, log = Terminal(), io.StringIO()
    for stream in (term, log):
        bar = _ProgressBar(["a", "b"], True, stream)
        bar.update("a", 5, 10)
        bar.done("a")
        bar.done("b")
        bar.draw(final=True)
    assert term.getvalue().startswith("\r[") and term.getvalue().endswith("\n")
    assert "\r" not in log.getvalue()
    assert log.getvalue().splitlines()[-1].startswith("[2/2] b done")


def test_licence_is_an_spdx_expression():
    """setuptools >= 77 warns on a table or a licence classifier; an SPDX string does not."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib

    root = Path(report_folder.__file__).resolve().parents[2]
    project = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert project["license"] == "Apache-2.0"
    assert not any(c.startswith("License ::") for c in project.get("classifiers", []))


def test_benchmark_checks_its_output_folder_first(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x", encoding="utf-8")
    assert cli.main(["benchmark", "--output", str(afile), "--states", "2", "--rounds", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: --output {str(afile)!r} is a file, not a folder"]
    with ReportFolder(tmp_path / "busy").locked() as folder:
        assert folder.is_dir()
        with pytest.raises(OutputFolderError, match="in use"):
            ReportFolder(tmp_path / "busy").locked().__enter__()
    assert _leftovers(tmp_path) == []
