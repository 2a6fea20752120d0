"""``m2hri memory forget`` on real files: every agent it can reach, transcripts and study runs, and a clear
account (no traceback, exit 3) of what another process held open."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest

from m2hri_edge.backends.fakes import HashEmbedder, ReplayChat
from m2hri_edge.cli import main
from m2hri_edge.config import MemoryConfig, config_from_dict
from m2hri_edge.memory import AgentMemory, MemoryRecord
from m2hri_edge.memory.cli import PARTIAL_EXIT
from m2hri_edge.planning.actions import ActionLibrary
from m2hri_edge.session import Components, build_session

REPO = Path(__file__).resolve().parents[2]
CONFIG = """
[[agents]]
name = "Nova"
robot_id = "nao1"
personality = {{ openness = 3, conscientiousness = 3, extraversion = 3, agreeableness = 3, neuroticism = 3 }}

[embed]
backend = "hash"

[memory]
long_term = true
data_dir = "{data}"

[session]
runs_dir = "{runs}"
"""
BOUNDS = {
    "head": {"yaw_rad": (-2.0857, 2.0857), "pitch_rad": (-0.672, 0.5149), "duration_s": (0.2, 5.0)},
    "walk_to": {"x_m": (-1.0, 1.0), "y_m": (-1.0, 1.0), "theta_rad": (-3.1416, 3.1416)},
    "turn": {"angle_rad": (-3.1416, 3.1416)},
}
SECRET = "vermilion"  # alice's words; nothing of alice's may keep it
BOB = "cello"  # bob's words; must survive


def _facts(data: Path, agent: str, user: str, text: str) -> None:
    cfg = MemoryConfig(long_term=True, data_dir=str(data), fsync=False)
    with AgentMemory(agent, cfg, embedder=HashEmbedder(), chat=None, session_id="s1") as mem:
        mem.ingest([MemoryRecord(id=f"{agent}-{user}", kind="semantic", user_id=user, text=text)])


def _echo(messages, schema):  # noqa: ANN001 - the ReplayChat responder signature
    """Each robot repeats what it heard, so its reply carries the user's words too."""
    if schema is None:
        return "??"
    heard = messages[-1].content.rsplit('says: "', 1)[-1].split('"', 1)[0]
    return json.dumps({"actions": [{"do": "speak", "text": f"You said {heard}"}]})


def _real_transcript(path: Path, turns: list[tuple[str, str]]) -> None:
    """A transcript written by a real Session (fake models), one turn per (user, text)."""
    cfg = config_from_dict({
        "agents": [{"name": "Nova", "robot_id": "nao_a", "pose": [0.0, 0.5, 0.0],
                    "personality": {"openness": 4, "conscientiousness": 3, "extraversion": 5,
                                    "agreeableness": 4, "neuroticism": 2}}],
        "llm": {"backend": "replay"},
        "embed": {"backend": "hash"},
        "twin": {"enabled": False},
        "coordinator": {"weights_file": str(REPO / "configs" / "coordinator_weights.toml")},
    }, "test")
    library = ActionLibrary(gestures=("nod",), postures=("Stand",), bounds=BOUNDS)
    session = build_session(cfg, Components(ReplayChat(responder=_echo), HashEmbedder(), library),
                            transcript_path=path)
    try:
        for user, text in turns:
            session.turn(text, user_id=user)
    finally:
        session.close()


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[tuple[Path, Path, Path]]:
    data, runs = tmp_path / "memory", tmp_path / "runs"
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(CONFIG.format(data=data, runs=runs), encoding="utf-8")
    for agent in ("Nova", "Orion"):
        _facts(data, agent, "alice", f"The user's favourite colour is {SECRET}")
        _facts(data, agent, "bob", f"The user plays the {BOB}")
    yield cfg, data, runs


def _bytes_under(folder: Path) -> bytes:
    return b"".join(p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file())


HOLDER = textwrap.dedent("""
    import sys
    from m2hri_edge.backends.fakes import HashEmbedder
    from m2hri_edge.config import MemoryConfig
    from m2hri_edge.memory import AgentMemory
    sys.argv = ["m2hri", "console", "--config", "lab.toml"]
    cfg = MemoryConfig(long_term=True, data_dir=sys.stdin.readline().strip(), fsync=False)
    mem = AgentMemory("Nova", cfg, embedder=HashEmbedder(), chat=None, session_id="live")
    print("ready", flush=True)
    sys.stdin.readline()
    mem.close()
""")


@pytest.fixture
def held(lab: tuple[Path, Path, Path]) -> Iterator[subprocess.Popen[str]]:
    """Nova's memory held open by another process (a running console session)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", HOLDER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, env=env, cwd=REPO)
    assert proc.stdin and proc.stdout
    proc.stdin.write(f"{lab[1]}\n")
    proc.stdin.flush()
    assert proc.stdout.readline().strip() == "ready"
    yield proc
    if proc.poll() is None:
        proc.stdin.write("done\n")
        proc.stdin.flush()
        proc.wait(30)


def test_forget_goes_on_past_a_locked_agent_and_names_it(
    lab: tuple[Path, Path, Path], held: subprocess.Popen[str], capsys: pytest.CaptureFixture[str]
) -> None:
    cfg, data, _ = lab
    assert main(["memory", "forget", "--config", str(cfg), "--user", "alice"]) == PARTIAL_EXIT
    out, err = capsys.readouterr()
    assert "Orion: removed 1 memories" in out
    assert "Nova: not forgotten" in err and f"pid {held.pid}" in err and "m2hri console" in err
    assert "Forget this participant" in err and "Traceback" not in err
    assert SECRET.encode() not in _bytes_under(data / "Orion") and BOB.encode() in _bytes_under(
        data / "Orion"
    )
    # once the session has ended, the same command finishes the job
    held.stdin.write("done\n")  # type: ignore[union-attr]
    held.stdin.flush()  # type: ignore[union-attr]
    held.wait(30)
    assert main(["memory", "forget", "--config", str(cfg), "--user", "alice"]) == 0
    assert "Nova: removed 1 memories" in capsys.readouterr().out
    assert SECRET.encode() not in _bytes_under(data)


def test_forget_redacts_transcripts_study_runs_and_their_videos(
    lab: tuple[Path, Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    cfg, data, runs = lab
    transcript = runs / "20260101-120000" / "transcript.jsonl"
    _real_transcript(transcript, [("bob", f"I play the {BOB} every day"),
                                  ("alice", f"My favourite colour is {SECRET}"),
                                  ("bob", "Do you like music?")])
    study = runs / "study" / "memory" / "on" / "s0-v0"
    _real_transcript(study / "session-1.jsonl", [("alice", f"I painted my door {SECRET}")])
    (study / "session-1.mp4").write_bytes(b"a video of the robots answering alice")
    _facts(study / "memory", "Nova", "alice", f"The user's door is {SECRET}")
    os.chmod(transcript, 0o600)
    before = transcript.read_text(encoding="utf-8").splitlines()

    assert main(["memory", "forget", "--config", str(cfg), "--user", "alice"]) == 0
    out = capsys.readouterr().out
    assert f"{transcript}: redacted" in out and "session-1.mp4: deleted" in out
    everything = _bytes_under(runs) + _bytes_under(data)
    assert SECRET.encode() not in everything and b"alice" not in everything
    assert not (study / "session-1.mp4").exists()
    after = transcript.read_text(encoding="utf-8").splitlines()
    assert len(after) == len(before) and transcript.stat().st_mode & 0o777 == 0o600
    old, new = [json.loads(x) for x in before], [json.loads(x) for x in after]
    assert [r["type"] for r in old] == [r["type"] for r in new]
    for o, n in zip(old, new, strict=True):
        if o["turn"] in (1, 3) or o["type"] in ("session_start", "session_end"):
            assert o == n, "bob's turns and the session records are untouched"
    alice_user = next(r for r in new if r["type"] == "user" and r["turn"] == 2)
    assert alice_user["text"] == "[forgotten]" and alice_user["user_id"] == "[forgotten]"
    # what happened stays readable: who answered, with which action
    decision = next(r for r in new if r["type"] == "decision" and r["turn"] == 2)
    assert decision["decision"]["selected"] == ["Nova"]
    reply = next(r for r in new if r["type"] == "policy" and r["turn"] == 2)
    assert reply["policy"]["actions"][0] == {"name": "speak", "params": {"text": "[forgotten]"}}
    assert BOB.encode() in transcript.read_bytes()
    # the replay command still reads the redacted transcript
    assert main(["replay", str(transcript)]) == 0


def test_keep_transcripts_leaves_them_and_a_held_sessions_transcript_is_left_and_named(
    lab: tuple[Path, Path, Path], held: subprocess.Popen[str], capsys: pytest.CaptureFixture[str]
) -> None:
    cfg, _, runs = lab
    done = runs / "a" / "transcript.jsonl"
    _real_transcript(done, [("alice", f"My favourite colour is {SECRET}")])
    running = runs / "b" / "transcript.jsonl"
    running.parent.mkdir(parents=True)
    running.write_bytes(done.read_bytes().rsplit(b"\n", 2)[0] + b"\n")  # no session_end: still being written
    snapshot = {p: p.read_bytes() for p in (done, running)}
    assert (
        main(["memory", "forget", "--config", str(cfg), "--user", "alice", "--keep-transcripts"])
        == PARTIAL_EXIT
    )
    assert {p: p.read_bytes() for p in snapshot} == snapshot
    capsys.readouterr()
    assert main(["memory", "forget", "--config", str(cfg), "--user", "alice"]) == PARTIAL_EXIT
    err = capsys.readouterr().err
    assert f"{running}: not redacted" in err and "may still be running" in err
    assert SECRET.encode() not in done.read_bytes() and running.read_bytes() == snapshot[running]


def test_a_transcript_another_process_still_appends_to_is_left_and_named(
    lab: tuple[Path, Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    cfg, _, runs = lab
    live = runs / "live" / "transcript.jsonl"
    _real_transcript(live, [("alice", f"My favourite colour is {SECRET}")])
    before = live.read_bytes()
    writer = subprocess.Popen([sys.executable, "-c", "import sys; f = open(sys.argv[1], 'a'); print('ready', "
                               "flush=True); sys.stdin.readline()", str(live)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert writer.stdout and writer.stdout.readline().strip() == "ready"
        assert main(["memory", "forget", "--config", str(cfg), "--user", "alice"]) == PARTIAL_EXIT
        err = capsys.readouterr().err
        assert f"{live}: not redacted: open in pid {writer.pid}" in err
        assert live.read_bytes() == before
    finally:
        writer.communicate("done\n", timeout=30)
    assert main(["memory", "forget", "--config", str(cfg), "--user", "alice"]) == 0
    assert SECRET.encode() not in live.read_bytes()


def test_a_runs_dir_that_is_a_file_is_bad_input(
    lab: tuple[Path, Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    cfg, data, _ = lab
    bad = data.parent / "notes.txt"
    bad.write_text("x", encoding="utf-8")
    assert main(["memory", "forget", "--config", str(cfg), "--user", "alice", "--runs-dir", str(bad)]) == 2
    assert f"--runs-dir {bad} is not a folder" in capsys.readouterr().err
    assert SECRET.encode() in _bytes_under(data), "bad input forgets nothing"


def test_a_damaged_store_is_named_and_the_others_are_forgotten(
    lab: tuple[Path, Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    cfg, data, _ = lab
    snapshot = next((data / "Nova").rglob("snapshot.m2m"))
    snapshot.write_bytes(snapshot.read_bytes()[:-5] + b"XXXXX")
    assert main(["memory", "forget", "--config", str(cfg), "--user", "alice"]) == PARTIAL_EXIT
    out, err = capsys.readouterr()
    assert "Orion: removed 1 memories" in out and "Nova: not forgotten" in err and "checksum" in err
    assert "Traceback" not in err and SECRET.encode() not in _bytes_under(data / "Orion")


def test_forgetting_a_user_whose_id_is_also_a_record_type_keeps_the_records_readable() -> None:
    from m2hri_edge.memory.privacy import redact_lines

    lines = [json.dumps({"type": "user", "turn": 1, "text": "hi, I am the user", "user_id": "someone"}),
             json.dumps({"type": "operator", "turn": 1, "control": "forget_participant", "user": "user"})]
    out, changed = redact_lines(lines, "user")
    assert changed == 1 and json.loads(out[0]) == json.loads(lines[0])
    assert json.loads(out[1]) == {"type": "operator", "turn": 1, "control": "forget_participant",
                                  "user": "[forgotten]"}
