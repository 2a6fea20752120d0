"""The console in a real headless Chromium against a twin-only session (planner replayed; the page is
under test).

Each test checks the effect where it happens: the transcript file, the session's working memory, the
twin robots on nao_client's side of the bridge, the agents' memory stores.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from tests.console.conftest import LINES, wait_until

pytestmark = pytest.mark.slow


def _by_css(driver, css: str):
    from selenium.webdriver.common.by import By

    return driver.find_elements(By.CSS_SELECTOR, css)


def _click(driver, element_id: str, timeout_s: float = 10.0) -> None:
    """Clicks the element once the page's layout lets it be clicked.

    The page fills rows as its state arrives ("Who answers next" gets a button per robot), which moves
    what is below; under CI load a click aimed at "Send" once landed on the growing row above it.
    """
    from selenium.common.exceptions import ElementClickInterceptedException

    deadline = time.monotonic() + timeout_s
    while True:
        element = _by_css(driver, f"#{element_id}")[0]
        try:
            driver.execute_script("arguments[0].scrollIntoView({block: 'center'})", element)
            element.click()
            return
        except ElementClickInterceptedException:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def _type(driver, element_id: str, text: str) -> None:
    box = _by_css(driver, f"#{element_id}")[0]
    box.clear()
    box.send_keys(text)


def _select(driver, element_id: str, value: str) -> None:
    from selenium.webdriver.support.ui import Select

    Select(_by_css(driver, f"#{element_id}")[0]).select_by_value(value)


def _open(driver, rt) -> None:
    driver.get(rt.url)
    wait_until(lambda: _by_css(driver, "#override button"), what="the page to load its state")
    wait_until(
        lambda: driver.execute_script("return document.body.dataset.lastEvent"), what="the event stream"
    )


def _transcript_lines(driver, agent: str) -> list[str]:
    return [e.text for e in _by_css(driver, f'#transcript .line[data-agent="{agent}"]')]


def test_turns_and_coordinator_scores_appear_as_the_session_runs(make_runtime, browser):
    rt = make_runtime()
    _open(browser, rt)
    browser.execute_script("window.notReloaded = true")
    _type(browser, "user-text", "Nova, what do you enjoy?")
    _click(browser, "user-send")
    row = wait_until(
        lambda: _by_css(browser, '.turn[data-turn="1"] .score[data-agent="Nova"]'), what="turn 1's scores"
    )
    decision = rt.records("decision")[0]["decision"]
    nova = next(s for s in decision["scores"] if s["agent"] == "Nova")
    assert f"{nova['score']:.2f}" in row[0].text and "selected" in row[0].get_attribute("class")
    orion_row = _by_css(browser, '.turn[data-turn="1"] .score[data-agent="Orion"]')[0]
    assert "selected" not in orion_row.get_attribute("class")
    assert f"tau {decision['tau']:.2f}" in _by_css(browser, '.turn[data-turn="1"] .scores')[0].text
    wait_until(lambda: any(LINES[0] in t for t in _transcript_lines(browser, "Nova")), what="Nova's reply")
    # the twin's verdict and the stage latencies of the turn
    details = _by_css(browser, '.turn[data-turn="1"]')[0].text
    assert "twin accepts Nova's speak" in details and "latency:" in details and "planner" in details
    assert "Nova perceives" in details and "Orion perceives" in details

    # a second turn streams in on the same page, with the operator's override of the coordinator
    next(b for b in _by_css(browser, "#override button") if b.text == "Orion answers").click()
    wait_until(lambda: rt.operator.override.choice == ("Orion",), what="the override to arrive")
    _type(browser, "user-text", "Nova, and what else?")
    _click(browser, "user-send")
    wait_until(
        lambda: _by_css(browser, '.turn[data-turn="2"] .score.selected[data-agent="Orion"]'), what="turn 2"
    )
    wait_until(lambda: any(LINES[1] in t for t in _transcript_lines(browser, "Orion")), what="Orion's reply")
    assert browser.execute_script("return window.notReloaded") is True
    second = rt.records("decision")[1]["decision"]
    assert second["selected"] == ["Orion"] and second["rule"] == "operator"
    assert "the coordinator chose Nova" in second["error"]
    assert rt.operator.override.choice is None  # the override was for that one turn


def test_an_unclear_turn_shows_the_look_and_its_reason(make_runtime, browser):
    from m2hri_edge.coordination.scoring import ScoreModel

    rt = make_runtime()
    rt.session.cfg = rt.session.cfg.with_overrides(coordinator={"outcomes": True})
    coordinator = rt.session.coordinator.inner  # the real Coordinator behind the operator's override
    coordinator.cfg = rt.session.cfg.coordinator
    # a respond probability of 0.45 against tau 0.5: within unclear_margin
    coordinator.model = ScoreModel({}, -0.2, {"volunteer": 0.15}, 0.5)
    _open(browser, rt)
    _type(browser, "user-text", "hm, I wonder")
    _click(browser, "user-send")
    shown = wait_until(lambda: _by_css(browser, '.turn[data-turn="1"] .scores .outcome'), what="the outcome")
    [step] = wait_until(lambda: rt.records("outcome"), what="the outcome record")
    assert step["step"] == "look" and step["reason"] in shown[0].text and "looks at the user" in shown[0].text
    wait_until(lambda: any("looks at the user" in e.text for e in _by_css(browser, "#transcript .line")),
               what="the outcome in the transcript")
    looked = wait_until(
        lambda: [r for r in rt.records("execution") if r["result"]["action"]["name"] == "head"],
        what="the look to run on the twin",
    )
    assert looked[0]["agent"] == step["agent"] and not rt.records("policy")  # nobody spoke


def test_emergency_stop_halts_the_twin_robots(make_runtime, browser):
    rt = make_runtime(twin_time_scale=1.0)  # nao_client's twins move in real time, so a stop lands mid-motion
    world = rt.nao_world()
    rest = dict(world.state("nao_a").joints)
    _open(browser, rt)
    _select(browser, "woz-agent", "Nova")
    _select(browser, "woz-gesture", "wave")
    _click(browser, "woz-send")

    def moved() -> float:
        now = world.state("nao_a").joints
        return max(abs(now[j] - rest[j]) for j in rest)

    wait_until(lambda: moved() > 0.05, what="Nova's wave to start on nao_client's twin")
    _click(browser, "estop")
    state = wait_until(lambda: _by_css(browser, "#stop-state.confirmed"), what="the stop to be acknowledged")[
        0
    ]
    assert "nao_a ✓" in state.text and "nao_b ✓" in state.text
    # the robots' side holds still where the stop caught it, mid-wave
    frozen = dict(world.state("nao_a").joints)
    time.sleep(0.6)
    assert world.state("nao_a").joints == frozen
    assert moved() > 0.05
    adapters = rt.nao.adapters
    assert adapters["nao_a"].stops >= 1 and adapters["nao_b"].stops >= 1
    wave = wait_until(
        lambda: [r for r in rt.records("execution") if r["result"]["action"]["name"] == "gesture"],
        what="the wave's result",
    )
    assert not wave[0]["result"]["ok"] and "stopped" in wave[0]["result"]["detail"]
    stop = rt.records("operator")[-1]
    assert stop["control"] == "emergency_stop" and stop["state"] == "confirmed"

    # halted until the operator resumes: nothing the page sends moves a robot
    _type(browser, "woz-text", "Are we moving again?")
    _select(browser, "woz-gesture", "")
    _click(browser, "woz-send")
    refused = wait_until(
        lambda: [r for r in rt.records("execution") if r["result"]["action"]["name"] == "speak"],
        what="the refused line",
    )
    assert refused[0]["result"]["reasons"] == ["emergency_stop"]
    assert not any(a["name"] == "speak" for a in adapters["nao_a"].performed)
    assert "halted" in _by_css(browser, "#run-state")[0].text


def test_a_wizard_line_is_spoken_by_the_chosen_robot(make_runtime, browser):
    rt = make_runtime()
    _open(browser, rt)
    _select(browser, "woz-agent", "Orion")
    _type(browser, "woz-text", "Welcome to the lab, please take a seat.")
    _select(browser, "woz-gesture", "nod")
    _click(browser, "woz-send")
    line = wait_until(lambda: _transcript_lines(browser, "Orion"), what="the wizard's line in the page")[0]
    assert "Welcome to the lab, please take a seat." in line and "(wizard)" in line
    # spoken and done by Orion's robot on nao_client's side, not by Nova's
    performed = wait_until(lambda: rt.nao.adapters["nao_b"].performed[1:], what="the nod")
    said = rt.nao.adapters["nao_b"].performed[0]
    assert said == {"name": "speak", "params": {"text": "Welcome to the lab, please take a seat."}}
    assert performed[0]["name"] == "gesture" and rt.nao.adapters["nao_a"].performed == []
    # the same validated path as the planner's actions: twin verdicts, then execution, in the transcript
    verdicts = [r for r in rt.records("verdict") if r.get("operator")]
    assert [v["accepted"] for v in verdicts] == [True, True]
    runs = [r for r in rt.records("execution") if r.get("operator")]
    assert [r["agent"] for r in runs] == ["Orion", "Orion"] and all(r["result"]["ok"] for r in runs)
    assert "Orion: Welcome to the lab, please take a seat." in rt.session.working_memory.lines()
    # the next planned turn sees the wizard's line as Orion's
    _type(browser, "user-text", "Orion, thank you.")
    _click(browser, "user-send")
    wait_until(
        lambda: any(LINES[0] in t for t in _transcript_lines(browser, "Orion")), what="Orion's planned reply"
    )
    prompts = [
        " ".join(m.content for m in c["messages"]) for c in rt.session.agents["Orion"].planner.chat.calls
    ]
    planned = [p for p in prompts if "Orion, thank you." in p and "You extract facts" not in p]
    assert planned and all("Welcome to the lab, please take a seat." in p for p in planned)


def _seed(rt) -> None:
    from m2hri_edge.memory import MemoryRecord

    facts = {
        "alex": ["alex loves pizza with olives", "alex has a dog called Rex", "alex studies physics"],
        "sam": ["sam loves pizza with pineapple", "sam plays the cello"],
    }
    for agent in rt.session.agents.values():
        records = [
            MemoryRecord(
                id=f"{agent.name}-{user}-{i}",
                kind="semantic",
                user_id=user,
                text=text,
                source_text=text,
                session_id="earlier",
                turn=i + 1,
            )
            for user, texts in facts.items()
            for i, text in enumerate(texts)
        ]
        assert agent.memory.ingest(records) == 5


def test_forgetting_a_participant_leaves_searches_for_them_empty(make_runtime, browser):
    rt = make_runtime()
    _seed(rt)
    _open(browser, rt)
    _click(browser, "tab-memory")
    wait_until(lambda: len(_by_css(browser, "#mem-user option")) == 2, what="the participants")
    _select(browser, "mem-agent", "Nova")
    _select(browser, "mem-user", "alex")
    _type(browser, "mem-query", "pizza")
    _click(browser, "mem-search")
    rows = wait_until(lambda: _by_css(browser, "#mem-results tr.memory"), what="search results")
    assert "alex loves pizza with olives" in rows[0].text and "session earlier turn 1" in rows[0].text
    assert not any("sam" in r.text for r in rows)

    # delete one entry of the other participant
    _select(browser, "mem-user", "sam")
    _click(browser, "mem-refresh")
    wait_until(lambda: len(_by_css(browser, "#mem-results tr.memory")) == 2, what="sam's memories")
    _by_css(browser, 'tr.memory[data-id="Nova-sam-1"] button.delete')[0].click()
    wait_until(lambda: len(_by_css(browser, "#mem-results tr.memory")) == 1, what="the deleted row to go")
    assert [r.id for r in rt.session.agents["Nova"].memory.records("sam")] == ["Nova-sam-0"]

    # forget alex: a wrong confirmation deletes nothing
    _select(browser, "mem-user", "alex")
    _click(browser, "forget")
    _type(browser, "forget-confirm-input", "alx")
    _click(browser, "forget-confirm-button")
    wait_until(lambda: "again to confirm" in _by_css(browser, "#message")[0].text, what="the refusal")
    assert len(rt.session.agents["Nova"].memory.records("alex")) == 3
    _type(browser, "forget-confirm-input", "alex")
    _click(browser, "forget-confirm-button")
    done = wait_until(lambda: _by_css(browser, "#forget-done"), what="the confirmation")[0]
    assert "3 memories of Nova" in done.text and "3 memories of Orion" in done.text

    for agent in rt.session.agents.values():
        assert agent.memory.search("pizza", "alex") == [] and agent.memory.records("alex") == []
        assert agent.memory.search("pizza with olives dog physics", "alex") == []
    wait_until(
        lambda: (
            browser.execute_script(
                "return Array.from(document.querySelectorAll('#mem-user option'), o => o.value).join()"
            )
            == "sam"
        ),
        what="alex to leave the participant list",
    )
    # the page's own search for alex comes back empty; sam keeps what was not deleted
    browser.execute_script("document.getElementById('mem-user').append(new Option('alex', 'alex'))")
    _select(browser, "mem-user", "alex")
    _click(browser, "mem-search")
    wait_until(lambda: _by_css(browser, "#mem-results p.empty"), what="an empty search")
    assert [r.text for r in rt.session.agents["Nova"].memory.records("sam")] == [
        "sam loves pizza with pineapple"
    ]
    assert len(rt.session.agents["Orion"].memory.records("sam")) == 2


def test_screenshots_of_the_main_views(make_runtime, browser, tmp_path):
    """Screenshots of the live, memory and stopped views; M2HRI_UPDATE_SCREENSHOTS=1 writes them to docs/."""
    import os

    rt = make_runtime(study=True)
    _seed(rt)
    _open(browser, rt)
    _type(browser, "user-text", "Hello Nova and Orion, both of you!")
    _click(browser, "user-send")
    wait_until(lambda: len(_by_css(browser, "#transcript .line")) >= 3, what="both replies")
    _select(browser, "woz-agent", "Orion")
    _type(browser, "woz-text", "The operator speaks through me.")
    _click(browser, "woz-send")
    wait_until(
        lambda: any("operator speaks" in t for t in _transcript_lines(browser, "Orion")),
        what="the wizard line",
    )
    wait_until(
        lambda: browser.execute_script(
            "const i = document.getElementById('twin-overview'); return i.complete && i.naturalWidth > 0"
        ),
        what="the twin view",
    )
    time.sleep(0.5)
    docs = (
        Path(__file__).resolve().parents[2] / "docs"
        if os.environ.get("M2HRI_UPDATE_SCREENSHOTS")
        else tmp_path
    )
    live = browser.get_screenshot_as_png()
    _click(browser, "tab-memory")
    _select(browser, "mem-user", "alex")
    _click(browser, "mem-refresh")
    wait_until(lambda: len(_by_css(browser, "#mem-results tr.memory")) == 3, what="alex's memories")
    memory = browser.get_screenshot_as_png()
    _click(browser, "tab-live")
    _click(browser, "estop")
    wait_until(lambda: _by_css(browser, "#stop-state.confirmed"), what="the confirmed stop")
    stopped = browser.get_screenshot_as_png()
    shots = (("console-live.png", live), ("console-memory.png", memory), ("console-stop.png", stopped))
    for name, png in shots:
        assert png.startswith(b"\x89PNG") and len(png) > 20_000
        (docs / name).write_bytes(png)


def test_a_study_block_runs_from_the_page_and_links_its_report(make_runtime, browser):
    rt = make_runtime(study=True)
    rt.server.study.variations = 1
    rt.server.study.max_turns = 2
    _open(browser, rt)
    _select(browser, "study-block", "coordination")
    _click(browser, "study-start")
    link = wait_until(
        lambda: _by_css(browser, '.study-run[data-block="coordination"] a.report'), 90, "the report"
    )
    folder = Path(rt.server.study.describe()["runs"]["coordination"]["folder"])
    assert sorted(p.name for p in (folder / "coordination").iterdir()) == ["coordinated", "uncoordinated"]
    link[0].click()
    browser.switch_to.window(browser.window_handles[-1])
    wait_until(
        lambda: "Coordination" in browser.find_element("tag name", "body").text, what="the report page"
    )
    assert (folder / "report" / "report.md").read_text(encoding="utf-8") in browser.find_element(
        "tag name", "body"
    ).text + "\n"
