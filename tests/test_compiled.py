"""The compiled path (bfr_qp.compiled): on when numba is there, same results as numpy.

numba is a dependency, so it is there and these tests exercise both paths:
the numpy functions (``BFR_QP_COMPILED=0``, or :func:`bfr_qp.compiled.numpy_path`)
and their numba compilations. Each kernel's own module test compares the two on its
inputs; here the whole controllers are compared on closed-loop runs.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bfr_qp import compiled
from bfr_qp.exceptions import InvalidParameterError

# Closed-loop runs of both paths agree to this (rad): numba may reorder sums, so
# the two differ by rounding, which a controller's feedback does not amplify.
TRAJECTORY_TOLERANCE = 1e-9

_RUN = """
import sys
import numpy as np
from bfr_qp import compiled
from bfr_qp.harness.methods import build_method
from bfr_qp.harness.runner import simulate_interleaved
from bfr_qp.harness.scenarios import load_scenario
sc = load_scenario(sys.argv[1]); robot, path, region = sc.build()
methods = ("classic", "bfr-analytic", "bfr-qp")
cs = {m: build_method(m, robot, path, region, sc.gains, "daqp") for m in methods}
runs = simulate_interleaved(cs, sc.start, sc.dt, float(sys.argv[2]))
np.savez(sys.argv[3], backend=compiled.backend(), **{m: runs[m][0].q for m in methods})
"""


def _run(scenario: str, seconds: float, out: Path, switch: str) -> dict:
    env = {**os.environ, "BFR_QP_COMPILED": switch}
    subprocess.run(
        [sys.executable, "-c", _RUN, scenario, str(seconds), str(out)],
        check=True,
        env=env,
        timeout=600,
    )
    with np.load(out) as data:
        return {k: data[k] for k in data.files}


def test_numba_is_installed_and_used() -> None:
    """CI installs every extra: without numba this fails rather than skips."""
    if os.environ.get("BFR_QP_COMPILED", "1") == "0":
        assert not compiled.enabled() and compiled.backend() == "numpy"
        return
    assert compiled.enabled()
    assert compiled.backend().startswith("numba ")


def test_every_kernel_is_compiled_from_its_numpy_function() -> None:
    for name, (function, used) in compiled.KERNELS.items():
        assert compiled.numpy_path(used) is function, name
        assert (used is not function) == compiled.enabled(), name


@pytest.mark.parametrize("value", ["2", "maybe"])
def test_bad_switch_is_refused(value: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BFR_QP_COMPILED", value)
    with pytest.raises(InvalidParameterError, match="BFR_QP_COMPILED"):
        compiled._wanted()


@pytest.mark.parametrize("value", ["0", "off", "1", ""])
def test_switch_values(value: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BFR_QP_COMPILED", value)
    assert compiled._wanted() == (value not in ("0", "off"))


@pytest.mark.parametrize("scenario", ["panda_spray", "iiwa14_weld_narrowing"])
def test_compiled_and_numpy_paths_give_the_same_runs(scenario: str, tmp_path: Path) -> None:
    """Classic, the analytic law and the QP (acceleration limits on) on 0.4 s of a scenario."""
    fast = _run(scenario, 0.4, tmp_path / "fast.npz", "1")
    slow = _run(scenario, 0.4, tmp_path / "slow.npz", "0")
    assert str(fast.pop("backend")).startswith("numba ")
    assert str(slow.pop("backend")) == "numpy"
    for method, q in slow.items():
        assert q.shape == fast[method].shape and q.shape[0] > 10, method
        assert np.abs(q - fast[method]).max() <= TRAJECTORY_TOLERANCE, method


def test_warm_up_compiles_the_kernels_a_run_reaches() -> None:
    """``make setup`` runs the warm-up: a law and the QP reach their kernels in it."""
    from bfr_qp.harness.warm import warm_kernels

    counts = warm_kernels(0.005, ["planar3_polish"])
    if not compiled.enabled():  # BFR_QP_COMPILED=0: nothing to compile
        assert counts == {}
        return
    assert set(counts) == set(compiled.KERNELS)
    assert sum(counts.values()) > 0  # compiled now or loaded from the disk cache


def test_every_kernel_is_cached_under_the_package_stamp() -> None:
    """A kernel's cache entry is stale when ANY library source changes, not just its own file.

    numba inlines the kernels a kernel calls (law_parts calls dead_zone's and
    pseudo_inverse's); with numba's own per-file stamp an edit of dead_zone.py left
    law.py's cached law_parts with the old code.
    """
    assert compiled.KERNELS
    if not compiled.enabled():  # BFR_QP_COMPILED=0: the kernels are the numpy functions
        assert all(f is used for f, used in compiled.KERNELS.values())
        return
    stamp = compiled.source_stamp()
    for name, (_, used) in compiled.KERNELS.items():
        locator = used._cache._impl.locator
        assert type(locator).__name__.startswith("BfrQp"), name
        assert locator.get_source_stamp() == stamp, name


def test_source_stamp_follows_every_library_file_but_not_the_harness(tmp_path: Path) -> None:
    (tmp_path / "qp").mkdir()
    (tmp_path / "harness").mkdir()
    for relative in ("law.py", "qp/fallback.py", "harness/report.py"):
        (tmp_path / relative).write_text("x = 1\n")
    first = compiled.source_stamp(tmp_path)
    (tmp_path / "harness/report.py").write_text("x = 2\n")
    assert compiled.source_stamp(tmp_path) == first
    (tmp_path / "qp/fallback.py").write_text("x = 2\n")
    second = compiled.source_stamp(tmp_path)
    assert second != first
    (tmp_path / "qp/new.py").write_text("")
    assert compiled.source_stamp(tmp_path) != second


_KERNEL_MODULE = """
from bfr_qp.compiled import kernel


@kernel
def total(a, b):
    return a.sum() + 2.0 * b.sum()
"""

_CALLS = """
import json, sys
import numpy as np
import numba.core.dispatcher as dispatcher
compiles = []
compile = dispatcher.Dispatcher.compile
def counted(self, sig):
    if self.py_func.__name__ == "total":
        compiles.append(str(sig))
    return compile(self, sig)
dispatcher.Dispatcher.compile = counted
sys.path.insert(0, sys.argv[1])
import kmod
w = np.arange(3.0)
r = np.arange(3.0)
r.setflags(write=False)
values = [kmod.total(w, w) for _ in range(5)] + [kmod.total(w, r) for _ in range(5)]
index = kmod.total._cache._cache_file
if sys.argv[2] == "swap":  # what two processes saving at once can leave: entries crossed
    entries = index._load_index()
    keys = list(entries)
    entries[keys[0]], entries[keys[1]] = entries[keys[1]], entries[keys[0]]
    index._save_index(entries)
print(json.dumps({"values": values, "compiles": len(compiles),
                  "overloads": len(kmod.total.overloads)}))
"""


def _calls(folder: Path, action: str = "") -> dict:
    import json

    done = subprocess.run(
        [sys.executable, "-c", _CALLS, str(folder), action],
        check=True,
        capture_output=True,
        text=True,
        timeout=600,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_a_cache_entry_of_another_signature_is_compiled_again(tmp_path: Path) -> None:
    """numba's cache index has no lock: two processes saving new signatures of one kernel
    at once can cross its entries. numba then registers the loaded code under the
    signature it holds, never the one asked for, and loads it again on every call
    (measured: seconds a call and hundreds of MB a run in the spin property test). A
    guarded kernel treats such an entry as a miss and writes it again."""
    (tmp_path / "kmod.py").write_text(_KERNEL_MODULE)
    if not compiled.enabled():  # BFR_QP_COMPILED=0: the kernel is the function itself
        first = _calls(tmp_path)
        assert first["values"] == [9.0] * 10
        return
    first = _calls(tmp_path, "swap")  # compiles both signatures, then crosses the entries
    assert first["values"] == [9.0] * 10
    assert first["compiles"] == 2 and first["overloads"] == 2
    crossed = _calls(tmp_path)  # each signature finds the other's code: two misses
    assert crossed["values"] == [9.0] * 10
    assert crossed["compiles"] == 2 and crossed["overloads"] == 2
    repaired = _calls(tmp_path)  # written again: both load, each once
    assert repaired["compiles"] == 2 and repaired["overloads"] == 2


def test_cache_writes_are_locked(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A kernel's index is written under an exclusive lock on the file beside it."""
    if not compiled.enabled():
        return
    import fcntl

    taken: list[int] = []
    flock = fcntl.flock
    monkeypatch.setattr(fcntl, "flock", lambda f, op: (taken.append(op), flock(f, op))[1])

    fake = type("Index", (), {"_index_path": str(tmp_path / "k.nbi"), "save": lambda *a: None})()
    dispatcher = type("D", (), {})()
    dispatcher._cache = type("C", (), {"_cache_file": fake, "load_overload": lambda *a: None})()
    assert compiled._guard_cache(dispatcher)
    dispatcher._cache._cache_file.save("key", b"data")
    assert dispatcher._cache.load_overload(("sig",), None) is None
    assert taken == [fcntl.LOCK_EX, fcntl.LOCK_SH]
    assert (tmp_path / "k.nbi.lock").exists()
    assert compiled._guard_cache(type("Plain", (), {})()) is False
