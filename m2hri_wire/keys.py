"""CurveZMQ key files for the bridge: generate, authorize, and load them safely.

A keys folder holds, for each named party, ``NAME.key`` (the public key, shareable) and
``NAME.key_secret`` (the secret key, mode 0600), in pyzmq's certificate format so
``zmq.auth.load_certificate`` reads them. nao_client accepts only the controllers whose public keys
lie in its allow-list folder (``authorized/``). Loading refuses a missing key, an empty allow-list
(which would accept any client), and any key file or folder that someone other than the current
user (or root) owns or could change, or a secret others could read (:mod:`m2hri_wire.trust`).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from m2hri_wire import trust
from m2hri_wire.trust import KeyFileError as KeyFileError  # importers name it here

APPROVAL_KEY_FILE = "approval.key"
_NAME_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


@dataclass(frozen=True)
class KeyPair:
    """A Curve25519 key pair as Z85 bytes (40 characters each)."""

    public: bytes
    secret: bytes


def _check_name(name: str) -> None:
    if not _NAME_RE.match(name):
        raise KeyFileError(f"key name {name!r} is not allowed; use letters, digits, '-' and '_' (1-64)")


def public_path(keys_dir: str | Path, name: str) -> Path:
    return Path(keys_dir) / f"{name}.key"


def secret_path(keys_dir: str | Path, name: str) -> Path:
    return Path(keys_dir) / f"{name}.key_secret"


def _cert_text(public: bytes, secret: bytes | None) -> str:
    lines = [
        "#   ZeroMQ CURVE certificate written by m2hri keys generate",
        "#   " + ("SECRET: keep this file private (mode 0600)" if secret else "public key: safe to share"),
        "metadata",
        "curve",
        f'    public-key = "{public.decode("ascii")}"',
    ]
    if secret is not None:
        lines.append(f'    secret-key = "{secret.decode("ascii")}"')
    return "\n".join(lines) + "\n"


def _make_folder(folder: Path, mode: int = 0o700) -> None:
    if not folder.exists():
        folder.mkdir(parents=True)
        os.chmod(folder, mode)  # explicit: a umask of 002 would leave it group-writable, which is refused


def _write_private(path: Path, text: str) -> None:
    # created 0600 from the start: a chmod after writing would leave a window where others can read
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(text)
    os.chmod(path, 0o600)


def generate(keys_dir: str | Path, name: str, *, force: bool = False) -> tuple[Path, Path]:
    """Writes a new key pair ``NAME.key`` / ``NAME.key_secret`` and returns their paths.

    Raises:
        KeyFileError: the files exist and ``force`` is False.
    """
    import zmq

    _check_name(name)
    folder = Path(keys_dir)
    _make_folder(folder)
    pub, sec = public_path(folder, name), secret_path(folder, name)
    if not force and (pub.exists() or sec.exists()):
        raise KeyFileError(f"{sec} already exists; pass --force to replace the key pair {name!r}")
    for p in (pub, sec):
        p.unlink(missing_ok=True)
    public, secret = zmq.curve_keypair()
    _write_private(sec, _cert_text(public, secret))
    pub.write_text(_cert_text(public, None), encoding="ascii")
    os.chmod(pub, 0o644)
    return pub, sec


def authorize(public_key_file: str | Path, allow_dir: str | Path, *, name: str | None = None) -> Path:
    """Copies a controller's public key into nao_client's allow-list folder; returns the new file."""
    src = Path(public_key_file)
    public = load_public(src)
    label = name or src.name.removesuffix(".key")
    _check_name(label)
    folder = Path(allow_dir)
    _make_folder(folder, 0o755)
    dst = folder / f"{label}.key"
    dst.write_text(_cert_text(public, None), encoding="ascii")
    os.chmod(dst, 0o644)
    return dst


def _parse(path: Path) -> dict[str, bytes]:
    try:
        text = path.read_text(encoding="ascii")
    except FileNotFoundError:
        raise KeyFileError(f"key file {path} is missing; create it with `m2hri keys generate`") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(f"cannot read key file {path}: {exc}") from None
    found: dict[str, bytes] = {}
    for line in text.splitlines():
        m = re.match(r'^\s*(public-key|secret-key)\s*=\s*"([^"]*)"\s*$', line)
        if m:
            value = m.group(2).encode("ascii")
            if len(value) != 40:
                raise KeyFileError(f"{path}: {m.group(1)} must be 40 Z85 characters, got {len(value)}")
            found[m.group(1)] = value
    if "public-key" not in found:
        raise KeyFileError(f"{path}: no public-key line; is this a ZeroMQ certificate?")
    return found


def check_private(path: str | Path) -> None:
    """Raises :class:`KeyFileError` unless only the current user (or root) controls ``path`` and its folder.

    The secret must be a regular file the current user or root owns, with no group or other
    permission bits; its folder must not be someone else's or writable by group or others.
    """
    p = Path(path)
    trust.check_folder(p.parent)
    trust.check_secret(p)


def load_pair(keys_dir: str | Path, name: str) -> KeyPair:
    """Loads ``NAME.key_secret`` after checking its permissions."""
    _check_name(name)
    sec = secret_path(keys_dir, name)
    check_private(sec)
    found = _parse(sec)
    if "secret-key" not in found:
        raise KeyFileError(f"{sec}: no secret-key line; this looks like a public key file")
    return KeyPair(found["public-key"], found["secret-key"])


def load_public(path: str | Path) -> bytes:
    """The public key in a ``.key`` (or ``.key_secret``) file."""
    return _parse(Path(path))["public-key"]


def load_pinned_public(path: str | Path) -> bytes:
    """The server key a controller pins, after checking that nobody else could have swapped it."""
    p = Path(path)
    trust.check_folder(p.parent)
    trust.check_trusted(p, "pinned nao_client key", "pose as nao_client to this controller")
    return load_public(p)


def load_allow_list(allow_dir: str | Path, keys_dir: str | Path | None = None) -> set[bytes]:
    """All public keys in the allow-list folder; refuses a missing, empty or unsafe one.

    Whoever can write the folder, a file in it, or a folder above it inside ``keys_dir`` can let
    a controller in: all of them must be the current user's (or root's) alone.
    """
    folder = Path(allow_dir)
    trust.check_folders(keys_dir if keys_dir is not None else folder, folder, "allow-list folder")
    if not folder.is_dir():
        raise KeyFileError(
            f"allow-list folder {folder} is missing; authorize a controller with `m2hri keys authorize`"
        )
    files = sorted(folder.glob("*.key"))
    for item in files:
        trust.check_trusted(item, "allow-list key", "authorize a controller")
    keys = {load_public(p) for p in files}
    if not keys:
        raise KeyFileError(
            f"allow-list folder {folder} holds no *.key files; nao_client will not accept any client "
            "without one (authorize a controller with `m2hri keys authorize`)"
        )
    return keys


# -- the twin's approval key (HMAC), shared by the controller's twin gate and nao_client ------------


def approval_key_path(keys_dir: str | Path) -> Path:
    return Path(keys_dir) / APPROVAL_KEY_FILE


def write_approval_key(keys_dir: str | Path, *, force: bool = False) -> Path:
    """Writes a new random 32-byte approval key (hex, mode 0600); returns its path."""
    path = approval_key_path(keys_dir)
    _make_folder(path.parent)
    if path.exists():
        if not force:
            raise KeyFileError(f"{path} already exists; pass --force to replace it")
        path.unlink()
    _write_private(path, os.urandom(32).hex() + "\n")
    return path


def load_approval_key(keys_dir: str | Path) -> bytes:
    """The approval key in ``keys_dir``, after checking that only its owner can read it.

    Raises:
        KeyFileError: missing, unsafe (see :func:`check_private`), not hex, or shorter than 16 bytes.
    """
    path = approval_key_path(keys_dir)
    check_private(path)
    text = path.read_text(encoding="ascii", errors="replace").strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise KeyFileError(
            f"approval key {path} is not hex; recreate it with `m2hri keys generate`"
        ) from None
    if len(key) < 16:
        raise KeyFileError(f"approval key {path} is too short ({len(key)} bytes; at least 16)")
    return key
