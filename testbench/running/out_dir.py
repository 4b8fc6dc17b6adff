"""The run folder: never silently reused, and a folder that cannot be written is one clear line.

A folder holds a run when it has a `result.json` or a `log.mcap`. `hilbench run` refuses it
unless `--force`, and `--force` removes only the files a run writes (`RUN_FILES`, and the
CAN frame logs `can.*`), so a user's own notes or plots in the folder survive and no stale
result sits next to the new one.
"""

from __future__ import annotations

import errno
from dataclasses import dataclass
from pathlib import Path

from hil.errors import HilError

RUN_MARKERS = ("result.json", "log.mcap")
RUN_FILES = ("result.json", "log.mcap", "log.mcap.damaged", "controller.log", "error.txt")
RUN_GLOBS = ("can.*",)  # can.log, can.asc, can.blf, can.csv: [log] can_formats
# what a full or read-only output medium looks like (as opposed to a bug)
OUTPUT_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES,
                 errno.EPERM, errno.ENOTDIR, errno.EIO}
EXIT_FAIL, EXIT_USAGE = 1, 2


@dataclass
class RunOutcome:
    """What a run left: its result.json content and its folder (here, not in run.py, so a
    supervising parent that never runs the plant need not import the run's modules)."""

    result: dict
    out_dir: Path

    @property
    def exit_code(self) -> int:
        return 0 if self.result["verdict"] == "pass" else 1


class OutputError(HilError):
    """The run's output cannot be written; `exit_code` 2 before the run starts, 1 after."""

    def __init__(self, message: str, exit_code: int = EXIT_FAIL) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def is_output_error(exc: BaseException) -> bool:
    return isinstance(exc, OSError) and exc.errno in OUTPUT_ERRNOS


def describe(out_dir: Path, exc: OSError) -> str:
    """One line: which folder, and what the system said."""
    where = f" ({exc.filename})" if exc.filename and str(exc.filename) != str(out_dir) else ""
    return f"cannot write the run's output in {out_dir}: {exc.strerror or exc}{where}"


def run_files(out_dir: Path) -> list[Path]:
    """The files of a previous run in this folder (only those a run writes)."""
    found = [out_dir / name for name in RUN_FILES if (out_dir / name).is_file()
             or (out_dir / name).is_symlink()]
    for pattern in RUN_GLOBS:
        found += sorted(p for p in out_dir.glob(pattern) if p.is_file() or p.is_symlink())
    return found


def holds_run(out_dir: Path) -> bool:
    return out_dir.is_dir() and any((out_dir / m).exists() or (out_dir / m).is_symlink()
                                    for m in RUN_MARKERS)


def refuse_reuse(out_dir: Path, force: bool = False) -> None:
    """Before anything is loaded: a folder holding a run is refused unless `force`."""
    if not force and holds_run(out_dir):
        raise OutputError(f"{out_dir} already holds a run (result.json or log.mcap); "
                          "use --force to replace it, or another --out", EXIT_USAGE)


def make_out_dir(out_dir: Path, clear: bool = False) -> None:
    """Once the configuration is known good: clear a previous run's files (`clear`, from
    --force), create the folder and prove it writable (exit 2 if not, nothing run yet)."""
    try:
        if clear and out_dir.is_dir():
            for path in run_files(out_dir):
                path.unlink()
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / ".hilbench-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputError(describe(out_dir, exc), EXIT_USAGE) from None
