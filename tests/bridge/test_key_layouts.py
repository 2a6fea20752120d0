"""Unsafe key layouts: each end refuses to start, naming the file and what is wrong (as OpenSSH does).

Every case starts from the safe layout `lab_config` makes (both key pairs, `authorized/`, the
approval key), changes one thing, and starts the end that reads it the way it starts for real:
nao_client loads the approval key, then its CURVE pair and the allow-list; the controller loads
its pair and the pinned nao_client key. Ownership cases need root (to chown to another uid).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
import zmq

from m2hri_edge.bridge.testing import lab_config
from m2hri_wire import keys
from m2hri_wire.security import KeySettings, SecurityError, secure_client, secure_server
from nao_client.testing import run_nao_client

OTHER_UID = 65534  # "nobody"
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


def chown_other(path: Path) -> None:
    os.chown(path, OTHER_UID, OTHER_UID, follow_symlinks=False)


def foreign_copy(src: Path, dst: Path) -> Path:
    """A copy of ``src`` (file or folder) owned by another user, for symlinks to point at."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    if src.is_dir():
        shutil.copytree(src, dst)
        for p in dst.iterdir():
            chown_other(p)
    else:
        shutil.copy2(src, dst)
    chown_other(dst)
    return dst


def replace_with_link(path: Path, target: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    else:
        path.unlink()
    path.symlink_to(target)


def start_nao_client(settings: KeySettings) -> None:
    keys.load_approval_key(settings.keys_dir)
    ctx = zmq.Context()
    sock = ctx.socket(zmq.ROUTER)
    try:
        auth = secure_server(ctx, sock, settings, "tcp://127.0.0.1:0")
        auth.stop()
    finally:
        sock.close(0)
        ctx.term()


def start_controller(settings: KeySettings) -> None:
    keys.load_approval_key(settings.keys_dir)  # the twin gate signs with it
    ctx = zmq.Context()
    sock = ctx.socket(zmq.DEALER)
    try:
        secure_client(sock, settings, "tcp://127.0.0.1:5757")
    finally:
        sock.close(0)
        ctx.term()


def _chmod(rel: str, mode: int) -> Callable[[Path], tuple[Path, dict]]:
    def change(k: Path) -> tuple[Path, dict]:
        os.chmod(k / rel, mode)
        return k / rel, {}

    return change


def _chown(rel: str) -> Callable[[Path], tuple[Path, dict]]:
    def change(k: Path) -> tuple[Path, dict]:
        chown_other(k / rel)
        return k / rel, {}

    return change


def _link_to_foreign(rel: str) -> Callable[[Path], tuple[Path, dict]]:
    def change(k: Path) -> tuple[Path, dict]:
        target = foreign_copy(k / rel, k.parent / "elsewhere" / Path(rel).name)
        replace_with_link(k / rel, target)
        return k / rel, {}

    return change


def _replace_with_folder(rel: str) -> Callable[[Path], tuple[Path, dict]]:
    def change(k: Path) -> tuple[Path, dict]:
        (k / rel).unlink()
        (k / rel).mkdir(mode=0o700)
        return k / rel, {}

    return change


def _fifo(rel: str) -> Callable[[Path], tuple[Path, dict]]:
    def change(k: Path) -> tuple[Path, dict]:
        (k / rel).unlink()
        os.mkfifo(k / rel, 0o600)
        return k / rel, {}

    return change


def _extra_foreign_allow_key(k: Path) -> tuple[Path, dict]:
    intruder = k / "authorized" / "intruder.key"
    shutil.copy(k / "authorized" / "controller.key", intruder)
    chown_other(intruder)
    return intruder, {}


def _allow_key_is_a_folder(k: Path) -> tuple[Path, dict]:
    (k / "authorized" / "evil.key").mkdir(mode=0o755)
    return k / "authorized" / "evil.key", {}


def _empty_allow_list(k: Path) -> tuple[Path, dict]:
    (k / "authorized" / "controller.key").unlink()
    return k / "authorized", {}


def _outside_allow_dir(mode: int) -> Callable[[Path], tuple[Path, dict]]:
    def change(k: Path) -> tuple[Path, dict]:
        outside = k.parent / "lab-allow"
        shutil.copytree(k / "authorized", outside)
        os.chmod(outside, mode)
        return outside, {"allow_dir": str(outside)}

    return change


S, A, C = "nao_client.key_secret", "approval.key", "controller.key_secret"
AK, PIN = "authorized/controller.key", "nao_client.key"
GW, OWN, NOTFILE = "writable by group or others", f"owned by uid {OTHER_UID}", "not a regular file"

# (case id, end that refuses, change, words in the refusal, needs root)
LAYOUTS = [
    ("server-secret-0640", start_nao_client, _chmod(S, 0o640), "readable by group or others (mode", False),
    ("server-secret-0604", start_nao_client, _chmod(S, 0o604), "mode 0604", False),
    ("server-secret-0620", start_nao_client, _chmod(S, 0o620), "writable or executable by group", False),
    ("server-secret-0610", start_nao_client, _chmod(S, 0o610), "mode 0610", False),
    ("server-secret-foreign", start_nao_client, _chown(S), OWN, True),
    ("server-secret-link-to-foreign", start_nao_client, _link_to_foreign(S), OWN, True),
    ("server-secret-is-a-folder", start_nao_client, _replace_with_folder(S), NOTFILE, False),
    ("approval-0644", start_nao_client, _chmod(A, 0o644), "mode 0644", False),
    ("approval-0660", start_nao_client, _chmod(A, 0o660), "mode 0660", False),
    ("approval-foreign", start_nao_client, _chown(A), OWN, True),
    ("approval-link-to-foreign", start_nao_client, _link_to_foreign(A), OWN, True),
    ("approval-is-a-fifo", start_nao_client, _fifo(A), NOTFILE, False),
    ("keys-dir-0777", start_nao_client, _chmod(".", 0o777), f"{GW} (mode 0777)", False),
    ("keys-dir-0775", start_nao_client, _chmod(".", 0o775), f"{GW} (mode 0775)", False),
    ("keys-dir-0757", start_nao_client, _chmod(".", 0o757), f"{GW} (mode 0757)", False),
    ("keys-dir-foreign", start_nao_client, _chown("."), OWN, True),
    ("authorized-0777", start_nao_client, _chmod("authorized", 0o777), f"{GW} (mode 0777)", False),
    ("authorized-0775", start_nao_client, _chmod("authorized", 0o775), f"{GW} (mode 0775)", False),
    ("authorized-foreign", start_nao_client, _chown("authorized"), OWN, True),
    ("authorized-link-to-foreign", start_nao_client, _link_to_foreign("authorized"), OWN, True),
    ("allow-key-0666", start_nao_client, _chmod(AK, 0o666), f"{GW} (mode 0666)", False),
    ("allow-key-0664", start_nao_client, _chmod(AK, 0o664), f"{GW} (mode 0664)", False),
    ("allow-key-foreign", start_nao_client, _chown(AK), OWN, True),
    ("allow-key-link-to-foreign", start_nao_client, _link_to_foreign(AK), OWN, True),
    ("extra-foreign-allow-key", start_nao_client, _extra_foreign_allow_key, OWN, True),
    ("allow-key-is-a-folder", start_nao_client, _allow_key_is_a_folder, NOTFILE, False),
    ("allow-list-empty", start_nao_client, _empty_allow_list, "holds no *.key files", False),
    ("outside-allow-dir-0777", start_nao_client, _outside_allow_dir(0o777), f"{GW} (mode 0777)", False),
    ("controller-secret-0644", start_controller, _chmod(C, 0o644), "mode 0644", False),
    ("controller-secret-foreign", start_controller, _chown(C), OWN, True),
    ("pinned-server-key-0666", start_controller, _chmod(PIN, 0o666), f"{GW} (mode 0666)", False),
    ("pinned-server-key-foreign", start_controller, _chown(PIN), OWN, True),
    ("controller-keys-dir-0777", start_controller, _chmod(".", 0o777), f"{GW} (mode 0777)", False),
    ("controller-approval-foreign", start_controller, _chown(A), OWN, True),
]


@pytest.fixture
def keys_dir(tmp_path) -> Path:
    return Path(lab_config(tmp_path).bridge.keys_dir)


def test_the_safe_layout_starts_both_ends(keys_dir):
    settings = KeySettings(str(keys_dir))
    start_nao_client(settings)
    start_controller(settings)


def test_there_are_at_least_21_unsafe_layouts():
    assert len(LAYOUTS) >= 21 and len({case[0] for case in LAYOUTS}) == len(LAYOUTS)


@pytest.mark.parametrize(
    ("start", "change", "words", "needs_root"),
    [case[1:] for case in LAYOUTS],
    ids=[case[0] for case in LAYOUTS],
)
def test_unsafe_layout_is_refused_naming_the_file_and_the_problem(keys_dir, start, change, words, needs_root):
    if needs_root and not IS_ROOT:
        pytest.skip("making a file another user owns needs root")
    culprit, overrides = change(keys_dir)
    settings = KeySettings(str(keys_dir), **overrides)
    with pytest.raises((keys.KeyFileError, SecurityError)) as info:
        start(settings)
    message = str(info.value)
    assert str(culprit) in message, message
    assert words in message, message


@pytest.mark.skipif(not IS_ROOT, reason="making a file another user owns needs root")
def test_nao_client_with_a_foreign_allow_list_key_exits_2_without_a_traceback(tmp_path):
    cfg = lab_config(tmp_path)
    culprit, _ = _extra_foreign_allow_key(Path(cfg.bridge.keys_dir))
    run = run_nao_client(cfg.bridge.keys_dir, tmp_path)
    assert run.returncode == 2, run.stderr
    assert str(culprit) in run.stderr and f"owned by uid {OTHER_UID}" in run.stderr
    assert "Traceback" not in run.stderr and "NAO_CLIENT_READY" not in run.stdout
