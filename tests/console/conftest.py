"""Fixtures for the console tests: a twin-only session served by the console, and headless Chromium.

The session crosses the whole chain as twin-ci does (twin gate -> encrypted bridge -> nao_client ->
the twin adapter), with nao_client served in this process so a test can read the twin robots' state
on nao_client's side. The page tests drive Debian's chromium through its chromedriver; they skip with
the reason when either is missing (scripts/setup.sh installs both when run as root).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")

# distinct lines, so the planner's echo check never removes a scripted reply
LINES = [
    "Hello there, nice to meet you.",
    "I love talking about the stars.",
    "Tea is my favourite drink.",
    "The weather looks calm today.",
    "Museums make me curious.",
    "Music helps me think.",
    "Trains are a fine way to travel.",
    "Gardens are peaceful places.",
]


def console_config(root: Path, **bridge: Any) -> Any:
    """Nova and Orion as in configs/twin-ci.toml, with the
    replayed planner and bridge state under ``root``."""
    from m2hri_edge.bridge.local import ensure_local_keys
    from m2hri_edge.config import config_from_dict, load_config

    base = load_config(REPO / "configs" / "twin-ci.toml")
    agents = [
        {
            "name": a.name,
            "robot_id": a.robot_id,
            "pose": list(a.pose),
            "voice": a.voice,
            "personality": dataclasses.asdict(a.personality),
        }
        for a in base.agents
    ]
    data = {
        "agents": agents,
        "llm": {"backend": "replay"},
        "embed": {"backend": "hash"},
        "coordinator": {"use_llm": False, "weights_file": str(REPO / "configs" / "coordinator_weights.toml")},
        "memory": {"long_term": True, "data_dir": str(root / "memory")},
        "twin": {"enabled": True},
        "execution": {"executor": "bridge"},
        "bridge": {
            "endpoint": "tcp://127.0.0.1:0",
            "keys_dir": str(root / "keys"),
            "state_dir": str(root / "state"),
            "spawn_client": False,
            "adapter": "twin",
            "timeout_ms": 500,
            "heartbeat_ms": 100,
            "watchdog_ms": 5000,
            **bridge,
        },
    }
    cfg = config_from_dict(data, "<console test>")
    ensure_local_keys(cfg)
    return cfg


def scripted_chat() -> Any:
    """A planner stand-in: the selected agent says the next of :data:`LINES`."""
    from m2hri_edge.backends.fakes import ReplayChat

    counter = itertools.count()

    def respond(messages: Any, schema: Any) -> str:
        if "facts" in (schema or {}).get("properties", {}):
            return json.dumps({"facts": [], "episode_importance": 2})  # the memory controller: episode only
        return json.dumps({"actions": [{"do": "speak", "text": LINES[next(counter) % len(LINES)]}]})

    return ReplayChat(responder=respond)


def study_config_file(root: Path) -> Path:
    """configs/twin-ci.toml with the replayed planner and
    hashed embeddings, for study blocks run from the page."""
    text = (REPO / "configs" / "twin-ci.toml").read_text(encoding="utf-8")
    for old, new in (
        ('backend = "llama_cpp"', 'backend = "replay"'),
        ('backend = "numpy"', 'backend = "hash"'),
        ("use_llm = true", "use_llm = false"),
        ('keys_dir = "data/keys"', f'keys_dir = "{root / "study-keys"}"'),
    ):
        assert old in text, f"configs/twin-ci.toml no longer has {old!r}"
        text = text.replace(old, new)
    path = root / "study.toml"
    path.write_text(text, encoding="utf-8")
    return path


class Runtime:
    """A console serving a session whose robots are twins behind an in-process nao_client."""

    def __init__(
        self,
        root: Path,
        *,
        chat: Any = None,
        host: str = "127.0.0.1",
        token: str | None = None,
        study: bool = False,
        **bridge: Any,
    ) -> None:
        from m2hri_edge.backends.fakes import HashEmbedder
        from m2hri_edge.bridge.executor import BridgeExecutor, bridge_approval_key
        from m2hri_edge.console.cli import open_console
        from m2hri_edge.execution.twin import TwinGate
        from m2hri_edge.planning.actions import ActionLibrary
        from m2hri_edge.session import build_session, load_components
        from nao_client.app import build_server

        cfg = console_config(root, **bridge)
        self.nao = build_server(cfg, adapter="twin").start()
        self.cfg = cfg.with_overrides(bridge={"endpoint": self.nao.endpoint})
        self.gate = TwinGate(self.cfg, approval_key=bridge_approval_key(self.cfg))
        self.executor = BridgeExecutor(self.cfg, mirror=self.gate.mirror)
        assert self.executor.wait_connected(10.0), "the in-process nao_client did not answer"
        components = load_components(
            self.cfg,
            chat=chat or scripted_chat(),
            embedder=HashEmbedder(),
            library=ActionLibrary.from_twin(self.cfg.planner.max_speech_chars),
        )
        self.transcript = root / "transcript.jsonl"
        self.session = build_session(
            self.cfg, components, executor=self.executor, gate=self.gate, transcript_path=self.transcript
        )
        study_config = study_config_file(root) if study else None
        self.server, self.operator = open_console(
            self.session,
            host=host,
            port=0,
            token=token,
            study_config=study_config,
            study_out=root / "study",
            components=components,
        )

    @property
    def url(self) -> str:
        return self.server.url

    def nao_world(self) -> Any:
        """The twin World nao_client drives: the robots' side of the bridge."""
        return next(iter(self.nao.adapters.values())).room.world

    def records(self, kind: str | None = None) -> list[dict[str, Any]]:
        lines = self.transcript.read_text(encoding="utf-8").splitlines()
        return [r for r in map(json.loads, lines) if kind is None or r["type"] == kind]

    def close(self) -> None:
        self.server.close()
        self.operator.close()
        self.session.close()
        self.executor.close()
        self.gate.close()
        self.nao.close()
        self.nao.guard.close()
        for adapter in self.nao.adapters.values():
            adapter.close()


@pytest.fixture
def make_runtime(tmp_path: Path) -> Iterator[Callable[..., Runtime]]:
    made: list[Runtime] = []

    def make(**kw: Any) -> Runtime:
        rt = Runtime(tmp_path / f"rt{len(made)}", **kw)
        made.append(rt)
        return rt

    yield make
    for rt in made:
        rt.close()


@pytest.fixture
def browser() -> Iterator[Any]:
    """Headless Chromium through Debian's chromedriver (no browser download)."""
    if CHROMIUM is None or CHROMEDRIVER is None:
        pytest.skip(
            "Debian's chromium and chromium-driver are not installed (scripts/setup.sh installs them as root)"
        )
    webdriver = pytest.importorskip(
        "selenium.webdriver", reason="selenium is not installed: pip install -e '.[console]'"
    )
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="m2hri-console-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-dev-shm-usage",
        "--window-size=1500,1000",
        f"--user-data-dir={profile}",
    ):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    driver.set_page_load_timeout(30)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def wait_until(predicate: Callable[[], Any], timeout_s: float = 15.0, what: str = "condition") -> Any:
    """Polls ``predicate`` until it returns something truthy; fails the test naming ``what``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
