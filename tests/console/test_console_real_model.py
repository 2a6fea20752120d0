"""The console over the real loop of configs/twin-ci.toml: the 0.5B planner, MiniLM, the spawned nao_client.

This is what ``m2hri console`` serves (``open_runtime`` builds it), watched in headless Chromium.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.console.conftest import wait_until
from tests.console.test_console_page import _by_css, _click, _open, _select, _transcript_lines, _type

REPO = Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.model, pytest.mark.slow]


@pytest.fixture
def real_console(tmp_path):
    from m2hri_edge.config import load_config
    from m2hri_edge.console.cli import open_console
    from m2hri_edge.models import ModelNotInstalledError, resolve
    from m2hri_edge.session import load_components
    from m2hri_edge.session_cli import open_runtime

    cfg = load_config(REPO / "configs" / "twin-ci.toml")
    for name in (cfg.llm.model, cfg.embed.model):
        try:
            resolve(name)
        except ModelNotInstalledError:
            pytest.skip(f"model {name} is not installed: run `m2hri models install {name}`")
    cfg = cfg.with_overrides(
        bridge={"keys_dir": str(tmp_path / "keys"), "state_dir": str(tmp_path / "state")}
    )
    transcript = tmp_path / "transcript.jsonl"
    session, cleanup = open_runtime(cfg, transcript, echo=None, components=load_components(cfg))
    server, operator = open_console(session, port=0)

    class Console:
        url = server.url

        @staticmethod
        def records(kind: str) -> list[dict]:
            lines = transcript.read_text(encoding="utf-8").splitlines()
            return [r for r in map(json.loads, lines) if r["type"] == kind]

    yield Console
    server.close()
    operator.close()
    cleanup()


def test_a_real_turn_streams_into_the_page(real_console, browser):
    _open(browser, real_console)
    _type(browser, "user-text", "Nova, what is your favourite season?")
    _click(browser, "user-send")
    scores = wait_until(
        lambda: _by_css(browser, '.turn[data-turn="1"] .score'), 60, "the coordinator's scores"
    )
    assert {s.get_attribute("data-agent") for s in scores} == {"Nova", "Orion"}
    wait_until(lambda: _by_css(browser, '.turn[data-turn="1"] .timing')[0].text, 120, "the turn to finish")
    decision = real_console.records("decision")[0]["decision"]
    assert decision["selected"][0] == "Nova"
    spoken = [
        r["result"]["action"]["params"]["text"]
        for r in real_console.records("execution")
        if r["agent"] == "Nova"
        and r["result"]["action"]["name"] == "speak"
        and r["result"]["ok"]
        and not r.get("cue")
    ]
    assert spoken, "Nova said nothing through the bridge"
    page = " ".join(_transcript_lines(browser, "Nova"))
    assert all(text in page for text in spoken)
    assert "twin accepts Nova's speak" in _by_css(browser, '.turn[data-turn="1"]')[0].text
    # the operator's controls over the same spawned nao_client
    _select(browser, "woz-agent", "Orion")
    _type(browser, "woz-text", "I will wait for my turn.")
    _click(browser, "woz-send")
    wait_until(
        lambda: any("wait for my turn" in t for t in _transcript_lines(browser, "Orion")),
        30,
        "the wizard line",
    )
    wizard = [r for r in real_console.records("execution") if r.get("operator")]
    assert wizard and wizard[0]["agent"] == "Orion" and wizard[0]["result"]["ok"]
    _click(browser, "estop")
    state = wait_until(lambda: _by_css(browser, "#stop-state.confirmed"), 15, "the stop's acknowledgement")[0]
    assert "nao_a ✓" in state.text and "nao_b ✓" in state.text
