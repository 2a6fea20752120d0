"""Model manager: manifest validation, offline installs from real wheel files, checksums and stamps.

The wheels here are small but real zip files with a ``.dist-info``; they reach the manager through the real
``pip download --no-index --find-links`` path, an importable distribution on ``sys.path``, or the wheel cache.
"""

from __future__ import annotations

import base64
import hashlib
import os
import re
import zipfile
from pathlib import Path

import pytest

from m2hri_edge import models as mm
from m2hri_edge.cli import main as cli_main
from m2hri_edge.models import hashing

# ---------------------------------------------------------------------------------------------
# helpers


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "_", name).lower()


def make_wheel(folder: Path, package: str, version: str, files: dict[str, bytes]) -> Path:
    """A minimal valid wheel holding ``files`` (member path -> bytes)."""
    folder.mkdir(parents=True, exist_ok=True)
    norm = _norm(package)
    info = f"{norm}-{version}.dist-info"
    members = dict(files)
    members[f"{info}/METADATA"] = f"Metadata-Version: 2.1\nName: {package}\nVersion: {version}\n".encode()
    members[f"{info}/WHEEL"] = b"Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\nTag: py3-none-any\n"
    record = []
    for name, data in members.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
        record.append(f"{name},sha256={digest},{len(data)}")
    record.append(f"{info}/RECORD,,")
    members[f"{info}/RECORD"] = ("\n".join(record) + "\n").encode()
    path = folder / f"{norm}-{version}-py3-none-any.whl"
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    return path


def install_dist(site: Path, package: str, version: str, files: dict[str, bytes]) -> None:
    """Lays out an installed distribution (files + dist-info with RECORD) under ``site``."""
    wheel = make_wheel(site / "_wheels", package, version, files)
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def file_entry(name: str, data: bytes, parts: list[dict[str, str]], **over: object) -> dict[str, object]:
    entry: dict[str, object] = {
        "name": name, "role": "chat", "kind": "file", "path": f"{name}.gguf", "size": len(data),
        "sha256": sha(data), "licence": "MIT", "upstream": "test/" + name,
        "sources": [{"type": "local"}, {"type": "packages", "parts": parts}],
    }
    entry.update(over)
    return entry


def write_manifest(path: Path, entries: list[dict[str, object]]) -> Path:
    """Writes entries as TOML (the subset of TOML this needs)."""

    def val(v: object) -> str:
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        raise TypeError(v)

    lines = ["format = 1"]
    for e in entries:
        lines.append("[[models]]")
        for k, v in e.items():
            if k != "sources":
                lines.append(f"{k} = {val(v)}")
        for s in e["sources"]:  # type: ignore[union-attr]
            lines.append("[[models.sources]]")
            lines += [f"{k} = {val(v)}" for k, v in s.items()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture
def env(tmp_path: Path) -> dict[str, Path]:
    """Separate folders for wheels (the 'index'), the wheel cache and the models."""
    return {k: tmp_path / k for k in ("wheels", "cache", "models")}


def offline_store(manifest: mm.Manifest, env: dict[str, Path]) -> mm.ModelStore:
    return mm.ModelStore(
        manifest, env["models"], wheel_cache=env["cache"],
        pip_args=("--no-index", "--find-links", str(env["wheels"])),
    )


A, B, C = b"GGUF" + b"a" * 3000, b"b" * 2500, b"c" * 17
TWO_PARTS = [
    {"package": "fake-part1", "version": "1.0", "member": "fake_part1/data/part01.bin"},
    {"package": "fake-part2", "version": "1.0", "member": "fake_part2/data/part02.bin"},
]


def two_part_wheels(env: dict[str, Path]) -> None:
    make_wheel(env["wheels"], "fake-part1", "1.0", {"fake_part1/data/part01.bin": A, "fake_part1/__init__.py": b""})
    make_wheel(env["wheels"], "fake-part2", "1.0", {"fake_part2/data/part02.bin": B})


# ---------------------------------------------------------------------------------------------
# installing


def test_pip_downloaded_parts_are_concatenated_in_order(env: dict[str, Path]) -> None:
    two_part_wheels(env)
    manifest = mm.manifest_from_dict({"models": [file_entry("tiny-chat", A + B, TWO_PARTS)]})
    store = offline_store(manifest, env)
    [path] = store.install(["tiny-chat"], progress=False)
    assert path == env["models"] / "tiny-chat.gguf"
    assert path.read_bytes() == A + B
    assert sorted(p.name for p in env["cache"].glob("*.whl")) == [
        "fake_part1-1.0-py3-none-any.whl", "fake_part2-1.0-py3-none-any.whl",
    ]
    assert store.status("tiny-chat").state == "verified"
    # nothing but the model and its stamp is left in the models directory
    assert sorted(p.name for p in env["models"].iterdir()) == [".tiny-chat.gguf.verified.json", "tiny-chat.gguf"]


def test_folder_model_joins_split_file_and_copies_the_rest(env: dict[str, Path]) -> None:
    make_wheel(env["wheels"], "fake-asr-part1", "2.0", {
        "fake_asr_part1/data/model.bin.part1": A, "fake_asr_part1/data/config.json": C,
        "fake_asr_part1/data/sub/vocab.txt": B,
    })
    make_wheel(env["wheels"], "fake-asr-part2", "2.0", {"fake_asr_part2/data/model.bin.part2": B})
    files = {"model.bin": A + B, "config.json": C, "sub/vocab.txt": B}
    parts = [
        {"package": "fake-asr-part1", "version": "2.0", "member": "fake_asr_part1/data/model.bin.part1", "dest": "model.bin"},
        {"package": "fake-asr-part2", "version": "2.0", "member": "fake_asr_part2/data/model.bin.part2", "dest": "model.bin"},
        {"package": "fake-asr-part1", "version": "2.0", "member": "fake_asr_part1/data/config.json", "dest": "config.json"},
        {"package": "fake-asr-part1", "version": "2.0", "member": "fake_asr_part1/data/sub/vocab.txt", "dest": "sub/vocab.txt"},
    ]
    tree = mm.tree_digest((rel, sha(data)) for rel, data in files.items())
    entry = file_entry("tiny-asr", b"", parts, role="asr", kind="folder", path="tiny-asr",
                       size=sum(map(len, files.values())), sha256=tree)
    store = offline_store(mm.manifest_from_dict({"models": [entry]}), env)
    [path] = store.install(["tiny-asr"], progress=True)  # the progress bar path too
    assert {p.relative_to(path).as_posix(): p.read_bytes() for p in path.rglob("*") if p.is_file()} == files
    assert mm.tree_sha256(path) == tree
    assert store.verify("tiny-asr").state == "verified"


def test_wrong_checksum_is_refused_and_leaves_no_file(env: dict[str, Path]) -> None:
    two_part_wheels(env)
    wrong = sha(b"something else")
    manifest = mm.manifest_from_dict({"models": [file_entry("tiny-chat", A + B, TWO_PARTS, sha256=wrong)]})
    store = offline_store(manifest, env)
    with pytest.raises(mm.InstallError) as err:
        store.install(["tiny-chat"], progress=False)
    msg = str(err.value)
    assert wrong in msg and sha(A + B) in msg and "tiny-chat" in msg
    assert not (env["models"] / "tiny-chat.gguf").exists()
    assert list(env["models"].iterdir()) == []  # no temp file, no stamp
    with pytest.raises(mm.ModelNotInstalledError, match="m2hri models install tiny-chat"):
        store.resolve("tiny-chat")


def test_leftover_of_a_killed_install_is_cleaned(env: dict[str, Path]) -> None:
    two_part_wheels(env)
    env["models"].mkdir()
    dead = env["models"] / ".tiny-chat.gguf.partial-999999999"  # no such pid
    dead.write_bytes(A)
    manifest = mm.manifest_from_dict({"models": [file_entry("tiny-chat", A + B, TWO_PARTS)]})
    offline_store(manifest, env).install(["tiny-chat"], progress=False)
    assert not dead.exists()


def test_wrong_size_is_refused(env: dict[str, Path]) -> None:
    two_part_wheels(env)
    entry = file_entry("tiny-chat", A + B, TWO_PARTS[:1])  # one part missing: right hash of A+B cannot match
    store = offline_store(mm.manifest_from_dict({"models": [entry]}), env)
    with pytest.raises(mm.InstallError, match=f"the parts hold {len(A)} B, the manifest expects {len(A + B)} B"):
        store.install(["tiny-chat"], progress=False)
    assert not (env["models"] / "tiny-chat.gguf").exists()


def test_cached_wheels_are_used_without_pip(env: dict[str, Path]) -> None:
    two_part_wheels(env)
    manifest = mm.manifest_from_dict({"models": [file_entry("tiny-chat", A + B, TWO_PARTS)]})
    offline_store(manifest, env).install(["tiny-chat"], progress=False)
    (env["models"] / "tiny-chat.gguf").unlink()
    # an index that does not exist: only the cache can serve now
    store = mm.ModelStore(manifest, env["models"], wheel_cache=env["cache"],
                          pip_args=("--no-index", "--find-links", str(env["wheels"] / "absent")))
    lines: list[str] = []
    [path] = store.install(["tiny-chat"], progress=False, log=lines.append)
    assert path.read_bytes() == A + B
    assert not any("downloading" in ln for ln in lines)


def test_broken_cached_wheel_is_fetched_again_and_dropped_on_request(env: dict[str, Path]) -> None:
    two_part_wheels(env)
    env["cache"].mkdir()
    (env["cache"] / "fake_part1-1.0-py3-none-any.whl").write_bytes(b"PK interrupted")
    manifest = mm.manifest_from_dict({"models": [file_entry("tiny-chat", A + B, TWO_PARTS)]})
    store = mm.ModelStore(manifest, env["models"], wheel_cache=env["cache"], keep_wheels=False,
                          pip_args=("--no-index", "--find-links", str(env["wheels"])))
    [path] = store.install(["tiny-chat"], progress=False)
    assert path.read_bytes() == A + B
    assert list(env["cache"].iterdir()) == []


def test_pip_failure_names_the_packages(env: dict[str, Path]) -> None:
    env["wheels"].mkdir()
    manifest = mm.manifest_from_dict({"models": [file_entry("tiny-chat", A + B, TWO_PARTS)]})
    with pytest.raises(mm.InstallError, match=r"pip download of fake-part1==1\.0, fake-part2==1\.0 failed"):
        offline_store(manifest, env).install(["tiny-chat"], progress=False)


def test_installed_distribution_is_preferred(env: dict[str, Path], tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    site = tmp_path / "site"
    install_dist(site, "fake-part1", "1.0", {"fake_part1/data/part01.bin": A})
    install_dist(site, "fake-part2", "1.0", {"fake_part2/data/part02.bin": B})
    monkeypatch.syspath_prepend(str(site))
    manifest = mm.manifest_from_dict({"models": [file_entry("tiny-chat", A + B, TWO_PARTS)]})
    lines: list[str] = []
    [path] = offline_store(manifest, env).install(["tiny-chat"], progress=False, log=lines.append)
    assert path.read_bytes() == A + B
    assert any("installed fake-part1==1.0" in ln for ln in lines)
    assert not env["cache"].exists()  # pip was never needed


def test_installed_distribution_of_another_version_is_not_used(env: dict[str, Path], tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    site = tmp_path / "site"
    install_dist(site, "fake-part1", "0.9", {"fake_part1/data/part01.bin": b"old"})
    monkeypatch.syspath_prepend(str(site))
    two_part_wheels(env)
    manifest = mm.manifest_from_dict({"models": [file_entry("tiny-chat", A + B, TWO_PARTS)]})
    [path] = offline_store(manifest, env).install(["tiny-chat"], progress=False)
    assert path.read_bytes() == A + B


def test_user_given_path_is_copied_in(env: dict[str, Path], tmp_path: Path) -> None:
    elsewhere = tmp_path / "usb"
    elsewhere.mkdir()
    (elsewhere / "tiny-chat.gguf").write_bytes(A + B)
    manifest = mm.manifest_from_dict({"models": [file_entry("tiny-chat", A + B, TWO_PARTS)]})
    [path] = offline_store(manifest, env).install(["tiny-chat"], progress=False, extra_paths=[elsewhere])
    assert path.read_bytes() == A + B and (elsewhere / "tiny-chat.gguf").exists()
    assert not env["cache"].exists()


def test_bad_local_copy_falls_through_to_packages(env: dict[str, Path], tmp_path: Path) -> None:
    bad = tmp_path / "bad.gguf"
    bad.write_bytes(B + A)
    two_part_wheels(env)
    manifest = mm.manifest_from_dict({"models": [file_entry("tiny-chat", A + B, TWO_PARTS)]})
    [path] = offline_store(manifest, env).install(["tiny-chat"], progress=False, extra_paths=[bad])
    assert path.read_bytes() == A + B


# ---------------------------------------------------------------------------------------------
# resolve, stamps, hand-dropped models


def test_stamp_makes_resolve_skip_hashing(env: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    two_part_wheels(env)
    manifest = mm.manifest_from_dict({"models": [file_entry("tiny-chat", A + B, TWO_PARTS)]})
    store = offline_store(manifest, env)
    store.install(["tiny-chat"], progress=False)
    calls: list[Path] = []
    real_hash = hashing._hash_file
    monkeypatch.setattr(hashing, "_hash_file", lambda p, cb=None: calls.append(p) or real_hash(p, cb))
    assert store.resolve("tiny-chat") == env["models"] / "tiny-chat.gguf"
    assert calls == []
    # same size, new content and mtime: the stamp no longer matches, so resolve rehashes and refuses it
    target = env["models"] / "tiny-chat.gguf"
    target.write_bytes(B + A)
    os.utime(target, ns=(1, 1))
    with pytest.raises(mm.ChecksumError, match="reinstall with: m2hri models install tiny-chat"):
        store.resolve("tiny-chat")
    assert calls == [target]
    assert store.verify("tiny-chat").state == "corrupt"


def test_hand_dropped_model_is_verified_once(env: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    manifest = mm.manifest_from_dict({"models": [file_entry("tiny-chat", A + B, TWO_PARTS)]})
    store = offline_store(manifest, env)
    env["models"].mkdir()
    (env["models"] / "tiny-chat.gguf").write_bytes(A + B)
    assert store.status("tiny-chat").state == "unverified"
    assert store.resolve("tiny-chat") == env["models"] / "tiny-chat.gguf"
    assert store.status("tiny-chat").state == "verified"
    assert mm.stamp_path(env["models"], manifest["tiny-chat"]).is_file()


def test_bad_hand_dropped_model_is_refused_then_replaced_by_install(env: dict[str, Path]) -> None:
    two_part_wheels(env)
    manifest = mm.manifest_from_dict({"models": [file_entry("tiny-chat", A + B, TWO_PARTS)]})
    store = offline_store(manifest, env)
    env["models"].mkdir()
    (env["models"] / "tiny-chat.gguf").write_bytes(A)
    with pytest.raises(mm.ChecksumError, match="size"):
        store.resolve("tiny-chat")
    store.install(["tiny-chat"], progress=False)
    assert store.resolve("tiny-chat").read_bytes() == A + B


def test_hand_dropped_folder_is_found(env: dict[str, Path]) -> None:
    files = {"config.json": C, "model.bin": A}
    entry = file_entry("tiny-embed", b"", TWO_PARTS[:1], role="embed", kind="folder", path="tiny-embed",
                       size=len(A) + len(C), sha256=mm.tree_digest((k, sha(v)) for k, v in files.items()))
    entry["sources"][1]["parts"] = [dict(TWO_PARTS[0], dest="model.bin")]  # type: ignore[index]
    store = offline_store(mm.manifest_from_dict({"models": [entry]}), env)
    folder = env["models"] / "tiny-embed"
    folder.mkdir(parents=True)
    for k, v in files.items():
        (folder / k).write_bytes(v)
    assert store.resolve("tiny-embed") == folder
    (folder / "extra.txt").write_bytes(b"x")  # a file nobody asked for changes the tree hash
    with pytest.raises(mm.ChecksumError):
        store.resolve("tiny-embed")


def test_resolve_errors_and_paths(tmp_path: Path, env: dict[str, Path]) -> None:
    manifest = mm.manifest_from_dict({"models": [file_entry("tiny-chat", A + B, TWO_PARTS)]})
    store = offline_store(manifest, env)
    with pytest.raises(mm.ModelNotInstalledError, match=r"run: m2hri models install tiny-chat"):
        store.resolve("tiny-chat")
    own = tmp_path / "mine.gguf"
    own.write_bytes(b"anything")
    assert store.resolve(own) == own and store.resolve(str(own)) == own
    with pytest.raises(mm.UnknownModelError, match="tiny-chat"):
        store.resolve("no-such-model")


def test_env_overrides_models_dir(env: dict[str, Path], monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    two_part_wheels(env)
    manifest_file = write_manifest(tmp_path / "manifest.toml", [file_entry("tiny-chat", A + B, TWO_PARTS)])
    monkeypatch.setenv(mm.MANIFEST_ENV, str(manifest_file))
    monkeypatch.setenv(mm.MODELS_DIR_ENV, str(env["models"]))
    assert mm.default_models_dir() == env["models"]
    env["models"].mkdir()
    (env["models"] / "tiny-chat.gguf").write_bytes(A + B)
    assert mm.resolve("tiny-chat") == env["models"] / "tiny-chat.gguf"
    monkeypatch.delenv(mm.MODELS_DIR_ENV)
    assert mm.default_models_dir() == Path(mm.__file__).resolve().parents[2] / "models"


# ---------------------------------------------------------------------------------------------
# manifest validation


GOOD = file_entry("tiny-chat", A, TWO_PARTS[:1])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"sha256": "abc"}, r"sha256: 'abc' must be 64 lower-case hex digits"),
        ({"role": "speech"}, r"role: 'speech' is not allowed; use one of chat, embed, asr, vision"),
        ({"kind": "blob"}, r"kind: 'blob' is not allowed"),
        ({"size": "12"}, r"size: expected int"),
        ({"size": 0}, r"size: 0 must be a positive"),
        ({"path": "../x.gguf"}, r"path: '../x.gguf' must be a plain file or folder name"),
        ({"licence": ""}, r"licence: must not be empty"),
        ({"colour": "red"}, r"unknown key 'colour'"),
        ({"sources": []}, r"sources: needs at least one"),
        ({"sources": [{"type": "http", "url": "x"}]}, r"sources\[0\]\.type: 'http' is not allowed"),
        ({"sources": [{"type": "packages", "parts": [dict(TWO_PARTS[0], dest="x")]}]},
         r"sources\[0\]\.parts\[0\]\.dest: only folder models name a destination"),
        ({"kind": "folder", "sources": [{"type": "packages", "parts": [dict(TWO_PARTS[0], dest="../../etc/x")]}]},
         r"sources\[0\]\.parts\[0\]\.dest: '\.\./\.\./etc/x' must be a relative path inside the folder"),
        ({"kind": "folder", "sources": [{"type": "packages", "parts": [TWO_PARTS[0]]}]},
         r"sources\[0\]\.parts\[0\]\.dest: missing"),
    ],
)
def test_bad_entry_names_file_and_entry(tmp_path: Path, change: dict[str, object], message: str) -> None:
    bad = dict(GOOD, **change)
    path = write_manifest(tmp_path / "manifest.toml", [GOOD, bad])
    with pytest.raises(mm.ManifestError, match=re.escape(str(path)) + r": models\[1\] \(tiny-chat\): " + message):
        mm.load_manifest(path)


def test_duplicate_and_missing(tmp_path: Path) -> None:
    path = write_manifest(tmp_path / "m.toml", [GOOD, dict(GOOD, path="other.gguf")])
    with pytest.raises(mm.ManifestError, match=r"models\[1\] \(tiny-chat\): name 'tiny-chat' is already used by models\[0\]"):
        mm.load_manifest(path)
    no_sha = {k: v for k, v in GOOD.items() if k != "sha256"}
    path = write_manifest(tmp_path / "m.toml", [no_sha])
    with pytest.raises(mm.ManifestError, match=r"models\[0\] \(tiny-chat\): sha256: missing"):
        mm.load_manifest(path)
    (tmp_path / "broken.toml").write_text("[[models]\n", encoding="utf-8")
    with pytest.raises(mm.ManifestError, match="broken.toml: not valid TOML"):
        mm.load_manifest(tmp_path / "broken.toml")
    with pytest.raises(mm.ManifestError, match="absent.toml: cannot read"):
        mm.load_manifest(tmp_path / "absent.toml")


REAL = mm.load_manifest()


@pytest.mark.parametrize("entry", REAL.entries, ids=REAL.names)
def test_every_manifest_entry(entry: mm.ModelEntry) -> None:
    assert entry.role in mm.ROLES and entry.licence and entry.upstream
    if entry.role == "addressee":
        # trained here: the file is committed under models/ and installed from there, checksum checked
        [source] = entry.sources
        [rel] = source.paths
        committed = Path(mm.__file__).resolve().parents[2] / "models" / rel
        assert source.type == "local" and committed.is_file()
        assert committed.stat().st_size == entry.size <= 25_000_000
        assert hashlib.sha256(committed.read_bytes()).hexdigest() == entry.sha256
        return
    assert [s.type for s in entry.sources] == ["local", "packages"]
    parts = entry.sources[1].parts
    for p in parts:
        assert re.fullmatch(r"[0-9]+(\.[0-9]+)*", p.version), "versions are exact pins"
        assert p.member.startswith(_norm(p.package) + "/"), "a member lives in its package's module"
    if entry.kind == "file":
        assert entry.role == "chat" and entry.path.endswith(".gguf")
        assert len({p.package for p in parts}) == len(parts), "each part from its own package"
    else:
        dests = {p.dest for p in parts}
        assert "config.json" in dests
        assert ("model.bin" if entry.role == "asr" else "model.safetensors") in dests
    # what every model is meant for, so that config defaults and the docs stay true
    expected_roles = {
        "smollm2-135m-instruct-q4_1": "chat", "qwen2.5-coder-0.5b-instruct-q4_k_m": "chat",
        "qwen2.5-coder-1.5b-instruct-q4_k_m": "chat", "all-minilm-l6-v2": "embed",
        "whisper-tiny-en": "asr", "whisper-base": "asr",
    }
    assert expected_roles[entry.name] == entry.role


def test_manifest_lists_the_offline_stack() -> None:
    assert set(REAL.names) == {
        "smollm2-135m-instruct-q4_1", "qwen2.5-coder-0.5b-instruct-q4_k_m", "qwen2.5-coder-1.5b-instruct-q4_k_m",
        "all-minilm-l6-v2", "whisper-tiny-en", "whisper-base", "addressee-minilm",
    }
    # the configs' defaults name models that exist in the manifest
    from m2hri_edge.config import CoordinatorConfig, EmbedConfig, LLMConfig, PerceptionConfig

    for default in (LLMConfig().model, EmbedConfig().model, PerceptionConfig().asr_model,
                    CoordinatorConfig().addressee_model):
        assert REAL.get(default) is not None


# ---------------------------------------------------------------------------------------------
# CLI


def _cli(env: dict[str, Path], manifest: Path, *args: str) -> int:
    return cli_main(["models", "--manifest", str(manifest), "--models-dir", str(env["models"]), *args])


def test_cli_install_list_verify(env: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    two_part_wheels(env)
    manifest = write_manifest(tmp_path / "m.toml", [file_entry("tiny-chat", A + B, TWO_PARTS),
                                                   file_entry("tiny-other", A, TWO_PARTS[:1], role="vision")])
    offline = ["--no-index", "--find-links", str(env["wheels"]), "--wheel-cache", str(env["cache"]), "--no-progress"]
    assert _cli(env, manifest, "install", "--role", "chat", *offline) == 0
    out = capsys.readouterr().out
    assert f"tiny-chat\t{env['models'] / 'tiny-chat.gguf'}" in out and "tiny-other" not in out
    assert _cli(env, manifest, "list") == 0
    rows = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()[1:]}
    assert re.search(r"\s+chat\s+6 kB\s+verified\s+/", rows["tiny-chat"]), rows
    assert re.search(r"\s+vision\s+3 kB\s+missing\s+/", rows["tiny-other"]), rows
    assert _cli(env, manifest, "verify", "--no-progress") == 0
    assert "tiny-chat\tverified" in capsys.readouterr().out
    (env["models"] / "tiny-chat.gguf").write_bytes(B + A)
    assert _cli(env, manifest, "verify", "--no-progress") == 1
    captured = capsys.readouterr()
    assert "tiny-chat\tcorrupt" in captured.out and "1 of 1 model(s) failed" in captured.err
    assert _cli(env, manifest, "verify", "tiny-other", "--no-progress") == 1
    assert "tiny-other\tmissing\trun: m2hri models install tiny-other" in capsys.readouterr().out
    assert _cli(env, manifest, "install", "nope", *offline) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown model 'nope'" in err[0]
    assert _cli(env, manifest, "install", *offline) == 1
    assert "name at least one model" in capsys.readouterr().err


def test_cli_install_for_config(env: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    two_part_wheels(env)
    manifest = write_manifest(tmp_path / "m.toml", [file_entry("tiny-chat", A + B, TWO_PARTS),
                                                   file_entry("tiny-asr", A, TWO_PARTS[:1], role="asr")])
    personality = "{ openness = 3, conscientiousness = 3, extraversion = 3, agreeableness = 3, neuroticism = 3 }"
    config = tmp_path / "x.toml"
    config.write_text(
        '[llm]\nmodel = "tiny-chat"\n[embed]\nbackend = "hash"\n[perception]\nasr_model = "tiny-asr"\n'
        '[coordinator]\naddressee_model = ""\n'
        f'[[agents]]\nname = "Nao"\nrobot_id = "r1"\npersonality = {personality}\n',
        encoding="utf-8",
    )
    offline = ["--no-index", "--find-links", str(env["wheels"]), "--wheel-cache", str(env["cache"]), "--no-progress"]
    assert _cli(env, manifest, "install", "--config", str(config), *offline) == 0
    assert (env["models"] / "tiny-chat.gguf").read_bytes() == A + B
    assert (env["models"] / "tiny-asr.gguf").read_bytes() == A
    config.write_text(config.read_text().replace('"tiny-asr"', '"missing-asr"'), encoding="utf-8")
    assert _cli(env, manifest, "install", "--config", str(config), *offline) == 1
    assert "perception.asr_model = 'missing-asr'" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# the real installed model


@pytest.mark.model
def test_installed_smollm2_matches_manifest() -> None:
    name = "smollm2-135m-instruct-q4_1"
    store = mm.default_store()
    path = store.path_of(name)
    if not path.exists():
        pytest.skip(f"{name} is not installed; run: m2hri models install {name}")
    status = store.verify(name)
    assert status.state == "verified", status.detail
    with open(path, "rb") as f:
        assert f.read(4) == b"GGUF"
