"""CurveZMQ key files for the bridge: generate, authorize, and load them safely.

A keys folder holds, for each named party, ``NAME.key`` (the public key, shareable) and
``NAME.key_secret`` (the secret key, mode 0600), in pyzmq's certificate format so
``zmq.auth.load_certificate`` reads them. nao_client accepts only the controllers whose public keys
lie in its allow-list folder (``authorized/``). Loading refuses a secret key that group or others
can read, a missing key, and an empty allow-list (which would accept any client).
"""

from __future__ import annotations

import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path

APPROVAL_KEY_FILE = "approval.key"
_NAME_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class KeyFileError(RuntimeError):
    """A key file is missing, unsafe or malformed; the message says which file and what to do."""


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
    folder.mkdir(parents=True, exist_ok=True)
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
    if not folder.exists():
        folder.mkdir(parents=True)
        os.chmod(folder, 0o755)  # explicit: a umask of 002 would leave it group-writable, which is refused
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
    """Raises :class:`KeyFileError` unless ``path`` exists and only its owner can read it."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise KeyFileError(f"secret key {p} is missing; create it with `m2hri keys generate`") from None
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"secret key {p} is not a regular file")
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeyFileError(
            f"secret key {p} is readable by group or others (mode {stat.S_IMODE(st.st_mode):04o}); "
            f"refusing to start. Run `chmod 600 {p}` (and consider the key leaked if others could read it)"
        )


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


def load_allow_list(allow_dir: str | Path) -> set[bytes]:
    """All public keys in the allow-list folder; refuses a missing or empty folder."""
    folder = Path(allow_dir)
    if not folder.is_dir():
        raise KeyFileError(
            f"allow-list folder {folder} is missing; authorize a controller with `m2hri keys authorize`"
        )
    # whoever can write here can let a controller in: the folder and its files must be the owner's alone
    for item in (folder, *sorted(folder.glob("*.key"))):
        mode = stat.S_IMODE(item.stat().st_mode)
        if mode & (stat.S_IWGRP | stat.S_IWOTH):
            raise KeyFileError(
                f"{item} is writable by group or others (mode {mode:04o}); anyone could authorize a "
                f"controller. Run `chmod go-w {item}`"
            )
    keys = {load_public(p) for p in sorted(folder.glob("*.key"))}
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
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        if not force:
            raise KeyFileError(f"{path} already exists; pass --force to replace it")
        path.unlink()
    _write_private(path, os.urandom(32).hex() + "\n")
    return path


def load_approval_key(keys_dir: str | Path) -> bytes:
    """The approval key in ``keys_dir``, after checking that only its owner can read it.

    Raises:
        KeyFileError: missing, readable by group/others, not hex, or shorter than 16 bytes.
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
