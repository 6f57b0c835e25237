"""Atomic file output: write to a temporary file, then rename it over the target.

An interrupted run therefore never leaves a half-written result file behind. The temporary files
live in a hidden folder ``.ctc-gym-tmp/`` beside the target (same file system, so the rename is
atomic) and are named ``<name>.pid<pid>.<random><suffix>``: a listing or glob of the output folder
never shows them, and the folder is removed again once empty. A temporary file left by a killed
process (its pid is no longer running) is deleted by the next write into that folder, or by
:func:`clean_stale_temp`.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path

_UMASK = os.umask(0)
os.umask(_UMASK)

#: Name of the hidden folder holding the temporary files, beside each target.
TEMP_DIR = ".ctc-gym-tmp"
_PID = re.compile(r"\.pid(\d+)\.")


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # exists (another user's) or unknown: keep its file
    return True


def clean_stale_temp(folder: str | os.PathLike) -> list[Path]:
    """Delete temporary files in ``folder``/.ctc-gym-tmp whose writer is dead; return them.

    The folder itself is removed when it ends up empty. Files of running processes are kept.
    """
    tmp_dir = Path(folder) / TEMP_DIR
    removed: list[Path] = []
    try:
        entries = list(tmp_dir.iterdir())
    except OSError:
        return removed
    for entry in entries:
        pids = _PID.findall(entry.name)
        if not pids or _pid_alive(int(pids[-1])):
            continue
        with contextlib.suppress(OSError):
            entry.unlink()
            removed.append(entry)
    _remove_if_empty(tmp_dir)
    return removed


def _remove_if_empty(tmp_dir: Path) -> None:
    with contextlib.suppress(OSError):  # not empty (another writer), or already gone
        tmp_dir.rmdir()


def _mkstemp(path: Path) -> str:
    tmp_dir = path.parent / TEMP_DIR
    for _ in range(10):  # another writer may remove the (empty) folder between the two calls
        tmp_dir.mkdir(parents=True, exist_ok=True)
        try:
            fd, tmp = tempfile.mkstemp(
                dir=tmp_dir, prefix=f"{path.name}.pid{os.getpid()}.", suffix=path.suffix
            )
        except FileNotFoundError:
            continue
        os.close(fd)
        return tmp
    raise OSError(f"cannot create a temporary file in {tmp_dir}")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[str]:
    """Yield a temporary path to write; on success it replaces ``path`` (mode 0666 & ~umask).

    The temporary path ends with ``path``'s suffix (for writers that infer the format from it).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temp(path.parent)
    tmp = _mkstemp(path)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
        _remove_if_empty(Path(tmp).parent)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)
