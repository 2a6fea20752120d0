"""Whether model content is intact: sha256 of files, the tree hash of folders, and verification stamps.

Hashing a 1 GB file takes seconds, so a successful check leaves a small stamp (sizes, mtimes, sha256) beside
the model; a later check with a fresh stamp only compares ``stat()`` results. A folder's checksum is a tree
hash, see :func:`tree_sha256`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from m2hri_edge.models.errors import ChecksumError
from m2hri_edge.models.manifest import ModelEntry

CHUNK = 1 << 20
_STAMP_VERSION = 1


def progress_bar(total: int, desc: str, enabled: bool) -> Any:
    """A tqdm bar over ``total`` bytes on stderr; ``enabled=False`` gives a silent one."""
    from tqdm import tqdm

    return tqdm(
        total=total, desc=desc, unit="B", unit_scale=True, unit_divisor=1024, disable=not enabled,
        file=sys.stderr, leave=False, dynamic_ncols=True,
    )


def _hash_file(path: Path, on_bytes: Callable[[int], object] | None = None) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(CHUNK):
            h.update(chunk)
            if on_bytes:
                on_bytes(len(chunk))
    return h.hexdigest()


def tree_files(folder: Path) -> list[tuple[str, Path]]:
    """(relative POSIX path, path) of every regular file below ``folder``, sorted by relative path."""
    out = []
    for root, dirs, files in os.walk(folder):
        dirs.sort()
        for name in files:
            p = Path(root) / name
            if p.is_file():
                out.append((p.relative_to(folder).as_posix(), p))
    return sorted(out)


def tree_digest(file_hashes: Iterable[tuple[str, str]]) -> str:
    """sha256 over ``"<relpath>\\0<sha256 hex>\\n"`` lines sorted by relpath (UTF-8)."""
    h = hashlib.sha256()
    for rel, digest in sorted(file_hashes):
        h.update(f"{rel}\0{digest}\n".encode())
    return h.hexdigest()


def tree_sha256(folder: str | Path, on_bytes: Callable[[int], object] | None = None) -> str:
    """The checksum of a folder model: :func:`tree_digest` over all its regular files, recursively."""
    folder = Path(folder)
    return tree_digest((rel, _hash_file(p, on_bytes)) for rel, p in tree_files(folder))


def content_size(path: Path) -> int:
    """Bytes of a file, or of all regular files below a folder."""
    if path.is_dir():
        return sum(p.stat().st_size for _, p in tree_files(path))
    return path.stat().st_size


def content_sha256(path: Path, progress: bool = False, desc: str = "") -> str:
    """sha256 of a file, or :func:`tree_sha256` of a folder, with an optional progress bar."""
    with progress_bar(content_size(path), desc or f"hashing {path.name}", progress) as bar:
        if path.is_dir():
            return tree_sha256(path, bar.update)
        return _hash_file(path, bar.update)


def _stat_map(path: Path) -> dict[str, list[int]]:
    if path.is_dir():
        files = tree_files(path)
    else:
        files = [("", path)]
    out = {}
    for rel, p in files:
        st = p.stat()
        out[rel] = [st.st_size, st.st_mtime_ns]
    return out


def stamp_path(models_dir: Path, entry: ModelEntry) -> Path:
    """Where the verification stamp of ``entry`` lives: a hidden JSON file beside the model."""
    return models_dir / f".{entry.path}.verified.json"


def write_stamp(models_dir: Path, entry: ModelEntry) -> None:
    """Records that ``entry``'s installed content matched the manifest (skipped on a read-only folder)."""
    target = models_dir / entry.path
    data = {"version": _STAMP_VERSION, "name": entry.name, "sha256": entry.sha256, "files": _stat_map(target)}
    stamp = stamp_path(models_dir, entry)
    tmp = stamp.with_name(stamp.name + f".tmp{os.getpid()}")
    try:
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True), encoding="utf-8")
        os.replace(tmp, stamp)
    except OSError:
        # a read-only models directory still works; it just rehashes on every resolve()
        with contextlib.suppress(OSError):
            tmp.unlink()


def stamp_is_fresh(models_dir: Path, entry: ModelEntry) -> bool:
    """True when the stamp names this checksum and the files' sizes and mtimes are unchanged."""
    try:
        data = json.loads(stamp_path(models_dir, entry).read_text(encoding="utf-8"))
        return bool(
            data.get("version") == _STAMP_VERSION
            and data.get("sha256") == entry.sha256
            and data.get("files") == _stat_map(models_dir / entry.path)
        )
    except (OSError, ValueError, AttributeError):
        return False


def check_content(entry: ModelEntry, path: Path, progress: bool, desc: str, hint: str = "") -> None:
    """Raises :class:`ChecksumError` unless ``path`` has the size and sha256 of ``entry``."""
    size = content_size(path)
    if size != entry.size:
        raise ChecksumError(f"{path}: size {size} B, the manifest expects {entry.size} B{hint}")
    check_size_and_hash(entry, size, content_sha256(path, progress, desc), str(path), hint)


def check_size_and_hash(entry: ModelEntry, size: int, actual: str, what: str, hint: str = "") -> None:
    """Raises :class:`ChecksumError` naming ``what`` unless size and digest are the manifest's."""
    if size != entry.size:
        raise ChecksumError(f"{what}: size {size} B, the manifest expects {entry.size} B{hint}")
    if actual != entry.sha256:
        raise ChecksumError(f"{what}: sha256 {actual}, the manifest expects {entry.sha256}{hint}")
