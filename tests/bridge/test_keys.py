"""Key files: modes, refusals with clear messages, the allow-list, the CLI."""

from __future__ import annotations

import os
import stat

import pytest
import zmq.auth

from m2hri_edge.cli import main as m2hri
from m2hri_wire import keys
from m2hri_wire.security import KeySettings, SecurityError, check_insecure_endpoint, secure_server


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_generate_writes_secret_0600_and_pyzmq_reads_the_pair(tmp_path):
    pub, sec = keys.generate(tmp_path, "controller")
    assert mode(sec) == 0o600 and mode(pub) == 0o644
    public, secret = zmq.auth.load_certificate(sec)
    assert keys.load_pair(tmp_path, "controller") == keys.KeyPair(public, secret)
    assert keys.load_public(pub) == public
    assert "secret-key" not in pub.read_text()


def test_generate_refuses_to_overwrite_without_force(tmp_path):
    keys.generate(tmp_path, "controller")
    first = keys.load_pair(tmp_path, "controller")
    with pytest.raises(keys.KeyFileError, match="--force"):
        keys.generate(tmp_path, "controller")
    keys.generate(tmp_path, "controller", force=True)
    assert keys.load_pair(tmp_path, "controller") != first


def test_world_readable_secret_is_refused_with_the_fix(tmp_path):
    _, sec = keys.generate(tmp_path, "nao_client")
    os.chmod(sec, 0o644)
    with pytest.raises(keys.KeyFileError) as info:
        keys.load_pair(tmp_path, "nao_client")
    assert "readable by group or others (mode 0644)" in str(info.value)
    assert f"chmod 600 {sec}" in str(info.value)


def test_missing_secret_and_bad_names_are_refused(tmp_path):
    with pytest.raises(keys.KeyFileError, match="missing; create it with `m2hri keys generate`"):
        keys.load_pair(tmp_path, "controller")
    with pytest.raises(keys.KeyFileError, match="not allowed"):
        keys.generate(tmp_path, "../evil")


def test_public_file_in_place_of_a_secret_is_refused(tmp_path):
    pub, sec = keys.generate(tmp_path, "controller")
    sec.unlink()
    pub.rename(sec)
    os.chmod(sec, 0o600)
    with pytest.raises(keys.KeyFileError, match="no secret-key line"):
        keys.load_pair(tmp_path, "controller")


def test_empty_or_missing_allow_list_refuses_to_accept_anyone(tmp_path):
    with pytest.raises(keys.KeyFileError, match="missing"):
        keys.load_allow_list(tmp_path / "authorized")
    (tmp_path / "authorized").mkdir(mode=0o755)
    os.chmod(tmp_path / "authorized", 0o755)
    with pytest.raises(keys.KeyFileError, match="will not accept any client"):
        keys.load_allow_list(tmp_path / "authorized")
    keys.generate(tmp_path, "controller")
    keys.authorize(tmp_path / "controller.key", tmp_path / "authorized")
    assert keys.load_allow_list(tmp_path / "authorized") == {keys.load_public(tmp_path / "controller.key")}
    os.chmod(tmp_path / "authorized", 0o777)
    with pytest.raises(keys.KeyFileError, match="writable by group or others"):
        keys.load_allow_list(tmp_path / "authorized")
    os.chmod(tmp_path / "authorized", 0o755)
    os.chmod(tmp_path / "authorized" / "controller.key", 0o666)
    with pytest.raises(keys.KeyFileError, match="chmod go-w"):
        keys.load_allow_list(tmp_path / "authorized")


def test_server_refuses_to_start_with_an_empty_allow_list(tmp_path):
    keys.generate(tmp_path, "nao_client")
    ctx = zmq.Context()
    sock = ctx.socket(zmq.ROUTER)
    try:
        with pytest.raises(SecurityError, match="nao_client refuses to start: allow-list folder"):
            secure_server(ctx, sock, KeySettings(str(tmp_path)), "tcp://127.0.0.1:1")
    finally:
        sock.close(0)
        ctx.term()


def test_insecure_mode_is_loopback_only():
    check_insecure_endpoint("tcp://127.0.0.1:5757")
    check_insecure_endpoint("ipc:///tmp/x")
    for endpoint in ("tcp://0.0.0.0:5757", "tcp://192.168.1.20:5757", "tcp://*:5757"):
        with pytest.raises(SecurityError, match="only allowed on loopback"):
            check_insecure_endpoint(endpoint)


def test_approval_key_is_private_and_checked(tmp_path):
    path = keys.write_approval_key(tmp_path)
    assert mode(path) == 0o600 and len(keys.load_approval_key(tmp_path)) == 32
    os.chmod(path, 0o640)
    with pytest.raises(keys.KeyFileError, match="mode 0640"):
        keys.load_approval_key(tmp_path)


def test_cli_generate_and_authorize(tmp_path, capsys):
    lab = tmp_path / "lab"
    assert m2hri(["keys", "generate", "--dir", str(lab), "--name", "nao_client"]) == 0
    ctl = tmp_path / "ctl"
    assert m2hri(["keys", "generate", "--dir", str(ctl)]) == 0
    assert mode(ctl / "controller.key_secret") == 0o600 and mode(ctl / "approval.key") == 0o600
    assert (ctl / "authorized" / "controller.key").exists()
    assert (
        m2hri(["keys", "authorize", str(ctl / "controller.key"), "--allow-dir", str(lab / "authorized")]) == 0
    )
    assert keys.load_allow_list(lab / "authorized") == {keys.load_public(ctl / "controller.key")}
    assert m2hri(["keys", "generate", "--dir", str(ctl)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert m2hri(["keys", "generate", "--dir", str(lab), "--approval"]) == 0
    assert mode(lab / "approval.key") == 0o600


def test_nao_client_with_a_0644_secret_fails_at_start_up_with_a_clear_message(tmp_path):
    from m2hri_edge.bridge.testing import lab_config
    from nao_client.testing import run_nao_client

    cfg = lab_config(tmp_path)
    sec = keys.secret_path(cfg.bridge.keys_dir, "nao_client")
    os.chmod(sec, 0o644)
    run = run_nao_client(cfg.bridge.keys_dir, tmp_path)
    assert run.returncode == 2
    assert "refuses to start" in run.stderr and "mode 0644" in run.stderr and "chmod 600" in run.stderr
    assert "NAO_CLIENT_READY" not in run.stdout
