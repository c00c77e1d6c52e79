"""Files written whole or not at all: a temporary file beside the target, flushed to disk and
renamed over it, so a process killed at any moment leaves the old file or the new one. And
`check_writable_dir`: an output directory checked before the work that fills it."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from dbhl.errors import DbhlError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path in `path`'s directory to write; when the block ends without an error it
    is fsynced, given an ordinary new file's permissions and renamed over `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: str | os.PathLike, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | os.PathLike, data: Any) -> Path:
    return write_text(path, json.dumps(data, indent=2) + "\n")


def save_figure(fig: Any, path: str | os.PathLike, *, dpi: int = 110) -> Path:
    """A matplotlib figure written whole (format from the suffix), then closed."""
    import matplotlib.pyplot as plt

    path = Path(path)
    if fig.get_layout_engine() is None:  # a figure made with constrained layout keeps it
        fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
    return path


def check_writable_dir(path: str | os.PathLike, what: str = "--out") -> Path:
    """`path` as a directory this process can write into, checked before any work is done: an
    existing directory, or one that can be made under its nearest existing parent (nothing is
    created). Else one DbhlError naming `what` and the reason."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise DbhlError(f"{what} {str(path)!r} is not a directory")
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise DbhlError(f"{what} {str(path)!r} cannot be made: {str(existing)!r} is not a "
                        "directory")
    try:  # the real test: os.access says yes to root on a read-only file system
        fd, probe = tempfile.mkstemp(prefix=".dbhl-write-check.", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise DbhlError(f"{what} {str(path)!r} is not writable ({err.strerror or err})") \
            from None
    return path
