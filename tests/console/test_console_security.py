"""The console's HTTP API on real sockets: token, Host, Origin and content-type checks, and a cross-site page.

A refused request must leave the robots untouched: each test checks nao_client's twins were never
stopped, not only the status code.
"""

from __future__ import annotations

import http.client
import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from m2hri_edge.console.server import ConsoleError, check_token
from tests.console.conftest import wait_until

TOKEN = "operator-token-for-the-lab-0123456789"


def request(
    rt,
    method: str,
    path: str,
    *,
    body: object = None,
    headers: dict[str, str] | None = None,
    host: str | None = None,
) -> tuple[int, dict]:
    conn = http.client.HTTPConnection("127.0.0.1", rt.server.port, timeout=10)
    sent = {"Host": host or f"127.0.0.1:{rt.server.port}", **(headers or {})}
    data = None
    if body is not None:
        data = body if isinstance(body, bytes) else json.dumps(body).encode()
        sent.setdefault("Content-Type", "application/json")
    conn.request(method, path, body=data, headers=sent)
    reply = conn.getresponse()
    raw = reply.read()
    conn.close()
    try:
        return reply.status, json.loads(raw)
    except ValueError:
        return reply.status, {"body": raw.decode("utf-8", "replace")}


def stops(rt) -> int:
    return sum(a.stops for a in rt.nao.adapters.values())


def test_beyond_loopback_every_request_needs_the_operators_token(make_runtime):
    rt = make_runtime(host="0.0.0.0", token=TOKEN)
    assert not rt.server.loopback
    status, reply = request(rt, "GET", "/")
    assert status == 401 and "?token=" in reply["error"]
    assert request(rt, "GET", "/api/state")[0] == 401
    assert request(rt, "GET", "/events")[0] == 401
    assert request(rt, "GET", "/twin/overview.png")[0] == 401
    assert request(rt, "GET", "/api/state?token=wrong-token-of-the-right-length")[0] == 401
    status, page = request(rt, "GET", f"/?token={TOKEN}")
    assert status == 200 and TOKEN in page["body"]
    # a state change without the token, with the token only in the URL, or with a wrong one: refused
    for headers, path in (
        ({}, "/api/stop"),
        ({}, f"/api/stop?token={TOKEN}"),
        ({"X-Console-Token": TOKEN[:-1] + "x"}, "/api/stop"),
    ):
        status, reply = request(rt, "POST", path, body={}, headers=headers)
        assert status == 401 and "X-Console-Token" in reply["error"]
    assert request(rt, "POST", "/api/wizard", body={"agent": "Nova", "text": "I should not speak."})[0] == 401
    assert stops(rt) == 0 and rt.nao.adapters["nao_a"].performed == []
    assert not [r for r in rt.records() if r["type"] == "operator"]
    status, reply = request(rt, "POST", "/api/stop", body={}, headers={"X-Console-Token": TOKEN})
    assert status == 200 and reply["state"] == "confirmed" and stops(rt) == 2


def test_cross_site_and_rebinding_requests_are_refused_on_loopback(make_runtime):
    rt = make_runtime()
    token = rt.server.token
    good = {"X-Console-Token": token}
    port = rt.server.port
    # reads need no token on loopback, but only under this console's own name (no DNS rebinding)
    assert request(rt, "GET", "/api/state")[0] == 200
    status, reply = request(rt, "GET", "/api/state", host=f"evil.example:{port}")
    assert status == 403 and "not this console" in reply["error"]
    assert request(rt, "POST", "/api/stop", body={}, headers=good, host=f"evil.example:{port}")[0] == 403
    # a page of another origin (another port is another origin) cannot change anything
    for headers in (
        {"Origin": f"http://127.0.0.1:{port + 1}"},
        {"Origin": "null"},
        {"Sec-Fetch-Site": "cross-site"},
        {"Sec-Fetch-Site": "same-site"},
    ):
        status, reply = request(rt, "POST", "/api/stop", body={}, headers={**good, **headers})
        assert status == 403 and "cross-site" in reply["error"]
    assert request(rt, "POST", "/api/stop", body={})[0] == 401
    # a form post (no custom header possible) and a text/plain fetch are refused too
    status, _ = request(rt, "POST", "/api/stop", body=b"{}", headers={**good, "Content-Type": "text/plain"})
    assert status == 415
    assert stops(rt) == 0
    status, reply = request(
        rt, "POST", "/api/stop", body={}, headers={**good, "Origin": f"http://127.0.0.1:{port}"}
    )
    assert status == 200 and stops(rt) == 2


def test_bad_requests_name_what_was_wrong_and_change_nothing(make_runtime):
    rt = make_runtime()
    good = {"X-Console-Token": rt.server.token}
    status, reply = request(rt, "POST", "/api/wizard", body={"agent": "Nobody", "text": "hi"}, headers=good)
    assert status == 400 and reply["error"] == "agent: unknown agent 'Nobody'; agents are Nova, Orion"
    status, reply = request(
        rt, "POST", "/api/wizard", body={"agent": "Nova", "gesture": "moonwalk"}, headers=good
    )
    assert status == 400 and "unknown gesture 'moonwalk', should be one of:" in reply["error"]
    status, reply = request(
        rt, "POST", "/api/wizard", body={"agent": "Nova", "text": "x" * 5000}, headers=good
    )
    assert status == 400 and "characters; at most" in reply["error"]
    status, reply = request(rt, "POST", "/api/wizard", body=b"{not json", headers=good)
    assert status == 400 and "not JSON" in reply["error"]
    status, reply = request(rt, "POST", "/api/override", body={"agents": ["Nova", "Ghost"]}, headers=good)
    assert status == 400 and "unknown agent 'Ghost'" in reply["error"]
    status, reply = request(rt, "POST", "/api/override", body={"agents": "Nova"}, headers=good)
    assert status == 400 and "expected a list of agent names or null, got 'Nova'" in reply["error"]
    status, reply = request(
        rt, "POST", "/api/memory/forget", body={"user": "alex", "confirm": ""}, headers=good
    )
    assert status == 400 and "again to confirm" in reply["error"]
    status, reply = request(rt, "POST", "/api/nothing", body={}, headers=good)
    assert status == 404 and "/api/nothing" in reply["error"]
    assert request(rt, "POST", "/api/turn", body=b"x" * 70_000, headers=good)[0] == 413
    assert rt.nao.adapters["nao_a"].performed == [] and rt.session.turn_index == 0


def test_the_browser_blocks_a_cross_site_page_from_stopping_the_robots(make_runtime, browser):
    """A page on another origin tries a no-cors fetch and a form post; neither reaches the robots."""
    rt = make_runtime()
    target = f"http://127.0.0.1:{rt.server.port}/api/stop"
    evil = f"""<html><body><form id=f method=post action="{target}" enctype="text/plain">
      <input name='{{"a":"' value='"}}'></form><script>
      fetch("{target}", {{method: "POST", mode: "no-cors", headers: {{"Content-Type": "text/plain"}},
                          body: "{{}}"}})
        .finally(() => {{ document.title = "fetched"; document.getElementById("f").submit(); }});
      </script></body></html>""".encode()

    class Evil(BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # noqa: N802
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(evil)))
            self.end_headers()
            self.wfile.write(evil)

        def log_message(self, *args: object) -> None:
            pass

    site = ThreadingHTTPServer(("127.0.0.1", 0), Evil)
    threading.Thread(target=site.serve_forever, daemon=True).start()
    try:
        browser.get(f"http://127.0.0.1:{site.server_address[1]}/")
        wait_until(lambda: browser.current_url.startswith(target), what="the form post to land")
        assert "cross-site" in browser.page_source or "X-Console-Token" in browser.page_source
    finally:
        site.shutdown()
        site.server_close()
    assert stops(rt) == 0 and rt.operator.last_stop is None


def test_binding_beyond_loopback_without_a_token_is_refused():
    with pytest.raises(ConsoleError, match="beyond loopback.*--token-file"):
        check_token("0.0.0.0", None)
    with pytest.raises(ConsoleError, match="at least 16 characters"):
        check_token("127.0.0.1", "short")
    assert len(check_token("127.0.0.1", None)) >= 16


def test_the_command_refuses_a_wide_bind_without_a_token(capsys, monkeypatch):
    from m2hri_edge.cli import main

    monkeypatch.delenv("M2HRI_CONSOLE_TOKEN", raising=False)
    assert main(["console", "--host", "0.0.0.0"]) == 2
    assert "needs an operator token" in capsys.readouterr().err
