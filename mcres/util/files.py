"""Atomic outputs: a reader never sees a half-written file or run folder.

Every file mcres writes goes through :func:`atomic_write` (a temporary sibling, renamed into
place) and every folder through :func:`staged_folder` (a hidden sibling, swapped in whole).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(temporary)`` and rename the temporary file to ``path``; on any error the
    temporary is removed and ``path`` is left as it was. Returns ``path``."""
    path = Path(path)
    temporary = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        write(temporary)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return path


def write_npz(path: str | Path, arrays: dict) -> Path:
    """``np.savez`` of ``arrays`` to ``path``, atomically (:func:`atomic_write`)."""
    import numpy as np

    def write(temporary: Path) -> None:
        with open(temporary, "wb") as fh:  # a file object: np.savez would add ".npz" to a name
            np.savez(fh, **arrays)

    return atomic_write(path, write)


def write_npy(path: str | Path, array) -> Path:
    """``np.save`` of one array to ``path``, atomically (:func:`atomic_write`)."""
    import numpy as np

    def write(temporary: Path) -> None:
        with open(temporary, "wb") as fh:  # a file object: np.save would add ".npy" to a name
            np.save(fh, array)

    return atomic_write(path, write)


def write_text(path: str | Path, text: str) -> Path:
    """:func:`atomic_write` of a UTF-8 text."""
    return atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


@contextmanager
def staged_folder(out_dir: str | Path) -> Iterator[Path]:
    """A hidden sibling of ``out_dir`` to fill; swapped in for ``out_dir`` when the block ends
    without an error, removed when it raises (an existing ``out_dir`` is then untouched)."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = out_dir.parent / f".{out_dir.name}.partial-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        yield staging
        old = None
        if out_dir.exists():
            old = out_dir.parent / f".{out_dir.name}.old-{os.getpid()}"
            os.replace(out_dir, old)
        os.replace(staging, out_dir)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
