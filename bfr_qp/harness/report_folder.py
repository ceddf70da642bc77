"""The report folder of ``bfr-qp compare``: checked first, locked, built aside, moved in whole.

A run never writes into the report folder it was given. :class:`ReportFolder` checks the
folder before anything is computed (a file in its place, a read-only folder or parent, a
folder that holds something other than a report: one-line :class:`OutputFolderError`),
takes a lock beside it (a second run into the same folder is refused while the first
holds it), and gives a staging folder beside it (``.<name>.partial-<pid>``) that the run
fills. :meth:`ReportFolder.commit` moves the finished report in place of the old one;
a run that fails or is interrupted leaves the old report whole and removes its staging
folder (docs/robustness.md, section 8).
"""

from __future__ import annotations

import os
import shutil
import signal
import stat
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import Any

from bfr_qp.exceptions import InvalidParameterError

__all__ = ["CARRIED_OVER", "OutputFolderError", "ReportFolder"]

#: Files of the old report that another command wrote (``bfr-qp benchmark``) and that a
#: new ``compare`` report keeps (its report.md embeds the benchmark table).
CARRIED_OVER = ("benchmark.json", "benchmark.md")

#: Files that mark a folder as a report (it may be replaced as a whole).
_REPORT_MARKERS = ("results.json", "report.md", "benchmark.json")

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: an exclusive-create lock file
    fcntl = None  # type: ignore[assignment]


class OutputFolderError(InvalidParameterError):
    """The output folder cannot take a report (a file, read-only, in use, not a report)."""


def _read_only(path: Path) -> bool:
    """No write permission for this process, or the owner's write bit cleared."""
    return not os.access(path, os.W_OK) or not (path.stat().st_mode & stat.S_IWUSR)


class _Lock:
    """An exclusive lock on a file beside the report folder (``flock``; gone with its holder)."""

    def __init__(self, path: Path):
        self.path = path
        self.fd: int | None = None

    def acquire(self, folder: Path) -> None:
        """Take the lock, or raise :class:`OutputFolderError` naming the holder."""
        while True:
            flags = os.O_RDWR | os.O_CREAT | (os.O_EXCL if fcntl is None else 0)
            try:
                fd = os.open(self.path, flags, 0o644)
            except FileExistsError:
                raise self._in_use(folder) from None
            if fcntl is not None:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    os.close(fd)
                    raise self._in_use(folder) from None
                try:  # the holder before us may have removed the file after we opened it
                    same = os.path.samestat(os.fstat(fd), os.stat(self.path))
                except FileNotFoundError:
                    same = False
                if not same:
                    os.close(fd)
                    continue
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            self.fd = fd
            return

    def _in_use(self, folder: Path) -> OutputFolderError:
        try:
            holder = self.path.read_text(encoding="utf-8").strip() or "?"
        except OSError:
            holder = "?"
        return OutputFolderError(
            f"--output {str(folder)!r} is in use by another bfr-qp run (pid {holder}; "
            f"lock file {str(self.path)!r}); wait for it or choose another folder"
        )

    def release(self) -> None:
        """Remove the lock file and let the lock go."""
        if self.fd is None:
            return
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass
        os.close(self.fd)
        self.fd = None


class ReportFolder:
    """Context manager: ``with ReportFolder(target) as staging: ...; folder.commit()``.

    Args:
        target: The report folder asked for (``--output``).

    Raises:
        OutputFolderError: On entering: ``target`` is a file, read-only, holds files
            but no report, contains the current directory, its parent cannot be
            written, or another run holds it.

    """

    def __init__(self, target: str | os.PathLike[str]):
        self.target = Path(os.path.realpath(target))  # a symlinked folder: its target
        self.parent = self.target.parent
        self.staging = self.parent / f".{self.target.name}.partial-{os.getpid()}"
        self._lock = _Lock(self.parent / f".{self.target.name}.lock")
        self.committed = False

    def check_writable(self) -> None:
        """Raise :class:`OutputFolderError` if files cannot be written into the target.

        A file in its place, a read-only target or parent, a parent that cannot be
        created (the parents are created).
        """
        t, shown = self.target, repr(str(self.target))
        if t.exists() and not t.is_dir():
            raise OutputFolderError(f"--output {shown} is a file, not a folder")
        try:
            self.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputFolderError(f"--output {shown}: cannot create its parent: {exc}") from exc
        if _read_only(self.parent):
            raise OutputFolderError(f"--output {shown}: its parent folder is read-only")
        if t.exists() and _read_only(t):
            raise OutputFolderError(f"--output {shown} is read-only")

    def _check(self) -> None:
        self.check_writable()
        t, shown = self.target, repr(str(self.target))
        if not t.exists():
            return
        if Path.cwd() == t or t in Path.cwd().parents:
            raise OutputFolderError(f"--output {shown} contains the current directory")
        if any(t.iterdir()) and not any((t / m).is_file() for m in _REPORT_MARKERS):
            raise OutputFolderError(
                f"--output {shown} holds files but no bfr-qp report (no results.json); "
                "it would be replaced: choose a new or empty folder"
            )

    @contextmanager
    def locked(self) -> Iterator[Path]:
        """Hold the folder's lock (no staging: for commands that add files, ``benchmark``).

        Yields:
            The target folder (created).

        Raises:
            OutputFolderError: Not writable, or in use by another run.

        """
        self.check_writable()
        self._lock.acquire(self.target)
        try:
            self.target.mkdir(exist_ok=True)
            yield self.target
        finally:
            self._lock.release()

    def __enter__(self) -> Path:
        self._check()
        self._lock.acquire(self.target)
        try:
            for stale in self.parent.glob(f".{self.target.name}.partial-*"):
                shutil.rmtree(stale, ignore_errors=True)  # left by a killed run
            self.staging.mkdir()
            for name in CARRIED_OVER:
                if (self.target / name).is_file():
                    shutil.copy2(self.target / name, self.staging / name)
        except BaseException:
            self._lock.release()
            raise
        return self.staging

    def commit(self) -> None:
        """Put the staging folder in place of the target (the old report is removed).

        Ctrl-C is held off (in the main thread) between the two renames.
        """
        main = threading.current_thread() is threading.main_thread()
        previous: Any = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            old = self.parent / f".{self.target.name}.old-{os.getpid()}"
            had_old = self.target.exists()
            if had_old:
                os.rename(self.target, old)
            try:
                os.rename(self.staging, self.target)
            except OSError:
                if had_old:
                    os.rename(old, self.target)
                raise
            self.committed = True
            if had_old:
                shutil.rmtree(old, ignore_errors=True)
        finally:
            if main and previous is not None:
                signal.signal(signal.SIGINT, previous)

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if not self.committed:
                shutil.rmtree(self.staging, ignore_errors=True)
        finally:
            self._lock.release()
