"""Where model files live and how they get there: copies land under a temp name and are renamed into place.

A killed install leaves only a ``.<path>.partial-<pid>`` beside the models, removed by the next install;
the final name only ever holds content whose size and sha256 matched the manifest.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import zipfile
from collections.abc import Callable
from pathlib import Path, PurePosixPath
from typing import Any, BinaryIO

from m2hri_edge.models.errors import ChecksumError, InstallError
from m2hri_edge.models.hashing import CHUNK, check_size_and_hash, progress_bar, tree_digest, tree_files
from m2hri_edge.models.manifest import REPO_MODELS_DIR, ModelEntry

MODELS_DIR_ENV = "M2HRI_MODELS_DIR"

# one reader: (open the bytes, their size); a plan: destination inside the model -> its readers, in order
Reader = tuple[Callable[[], BinaryIO], int]
Plan = list[tuple[str, list[Reader]]]


def default_models_dir() -> Path:
    """``$M2HRI_MODELS_DIR`` if set, else the repository's ``models/`` folder."""
    env = os.environ.get(MODELS_DIR_ENV, "").strip()
    return Path(env).expanduser() if env else REPO_MODELS_DIR


def file_reader(path: Path) -> Reader:
    """A reader of the whole file ``path``."""

    def opener() -> BinaryIO:
        return open(path, "rb")

    return opener, path.stat().st_size


def assemble(models_dir: Path, entry: ModelEntry, plan: Plan, progress: bool) -> None:
    """Writes ``plan`` (dest -> ordered readers) to a temp name, verifies it, then renames it into place."""
    target = models_dir / entry.path
    tmp = models_dir / f".{entry.path}.partial-{os.getpid()}"
    remove_stale_partials(models_dir, entry.path)
    total = sum(size for _, readers in plan for _, size in readers)
    if total != entry.size:
        # known before a byte is copied, which matters for a 1 GB model
        raise ChecksumError(f"{entry.name}: the parts hold {total} B, the manifest expects {entry.size} B")
    try:
        hashes = []
        with progress_bar(total, entry.name, progress) as bar:
            for dest, readers in plan:
                out = tmp / dest if entry.kind == "folder" else tmp
                digest = _write_joined(out, readers, bar)
                hashes.append((PurePosixPath(dest).as_posix() if dest else "", digest))
        actual = tree_digest(hashes) if entry.kind == "folder" else hashes[0][1]
        check_size_and_hash(entry, total, actual, f"{entry.name}: assembled content")
        if entry.kind == "folder":
            for d in sorted({p.parent for _, p in tree_files(tmp)} | {tmp}, reverse=True):
                _fsync_dir(d)
        _replace(tmp, target)
        _fsync_dir(models_dir)
    except (OSError, zipfile.BadZipFile) as exc:
        raise InstallError(f"{entry.name}: writing {tmp} failed: {exc}") from exc
    finally:
        remove(tmp)


def _write_joined(out: Path, readers: list[Reader], bar: Any) -> str:
    """Concatenates ``readers`` into ``out``, synced to disk; returns the sha256 of what was written."""
    out.parent.mkdir(parents=True, exist_ok=True)
    h = hashlib.sha256()
    with open(out, "wb") as f:
        for opener, _ in readers:
            with opener() as src:
                while chunk := src.read(CHUNK):
                    f.write(chunk)
                    h.update(chunk)
                    bar.update(len(chunk))
        f.flush()
        os.fsync(f.fileno())
    return h.hexdigest()


def remove_stale_partials(models_dir: Path, name: str) -> None:
    """Deletes temp copies left by killed installs (their pid is gone) and our own earlier one."""
    for p in models_dir.glob(f".{_glob_escape(name)}.partial-*"):
        pid_text = p.name.rsplit("-", 1)[-1]
        if not pid_text.isdigit():
            continue
        pid = int(pid_text)
        alive = pid != os.getpid()
        if alive:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                alive = False
            except PermissionError:
                pass
        if not alive:
            remove(p)


def _glob_escape(text: str) -> str:
    """``text`` with glob metacharacters quoted."""
    return re.sub(r"([*?\[])", r"[\1]", text)


def remove(path: Path) -> None:
    """Deletes a file or a whole folder; a missing one is fine."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _replace(tmp: Path, target: Path) -> None:
    """Atomic for files; a folder replacing an old folder moves the old one aside first."""
    if target.is_dir() and not target.is_symlink():
        old = target.with_name(f".{target.name}.old-{os.getpid()}")
        remove(old)
        os.replace(target, old)
        os.replace(tmp, target)
        remove(old)
    else:
        os.replace(tmp, target)


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

