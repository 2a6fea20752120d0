"""Bridge benchmark: round trip (send -> done) of a no-op action on loopback, and commands per second.

Run with ``m2hri bridge bench``. nao_client runs as a subprocess on a random loopback port with the
recording adapter and the real guard (approval check and twin re-validation of a short ``speak``),
once with CURVE and once in insecure mode, so the difference is the cost of encryption and
authentication.
"""

from __future__ import annotations

import statistics
import tempfile
import threading
import time
from typing import Any


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q * (len(ordered) - 1))))]


def _one_mode(root: str, insecure: bool, n: int, throughput_n: int) -> dict[str, Any]:
    from m2hri_edge.bridge.client import BridgeClient
    from m2hri_edge.bridge.local import spawn_local_client
    from m2hri_edge.bridge.testing import approve, lab_config
    from m2hri_wire.security import KeySettings

    # nao_client refuses a deadline beyond its command_ttl_ms: 30 s covers a queue full of throughput callers
    cfg = lab_config(
        root, insecure=insecure, robots=("nao_a",), timeout_ms=2000, heartbeat_ms=500, command_ttl_ms=30_000
    )
    # nao_client in its own process, as on the lab machine: the two ends do not share one GIL
    handle = spawn_local_client(cfg, adapter="recording")
    client = BridgeClient(
        handle.endpoint, KeySettings.from_config(cfg.bridge), timeout_ms=2000, heartbeat_ms=500
    )
    try:
        client.wait_connected(10)
        action = {"name": "speak", "params": {"text": "ok"}}
        # nao_client accepts each approval once, as the twin gate issues one per action
        approvals = [approve(cfg, "nao_a", action, ttl_s=3600) for _ in range(n + 50)]
        for approval in approvals[:50]:  # warm-up
            client.command("nao_a", [(action, approval)], ttl_s=10)
        rtt = []
        for approval in approvals[50:]:
            t0 = time.perf_counter()
            reply = client.command("nao_a", [(action, approval)], ttl_s=10)
            rtt.append(time.perf_counter() - t0)
            assert reply.type == "done", reply.body
        # throughput: 8 caller threads keep the robot's queue busy
        done = 0
        lock = threading.Lock()
        per_thread = throughput_n // 8

        def caller() -> None:
            nonlocal done
            for _ in range(per_thread):
                approval = approve(cfg, "nao_a", action, ttl_s=3600)
                if client.command("nao_a", [(action, approval)], ttl_s=30).type == "done":
                    with lock:
                        done += 1

        threads = [threading.Thread(target=caller) for _ in range(8)]
        t0 = time.perf_counter()
        for t in threads:
            t.start()
        for t in threads:
            t.join(300)
        elapsed = time.perf_counter() - t0
    finally:
        client.close()
        handle.stop()
    return {
        "p50_ms": _percentile(rtt, 0.5) * 1000,
        "p99_ms": _percentile(rtt, 0.99) * 1000,
        "mean_ms": statistics.fmean(rtt) * 1000,
        "per_s": done / elapsed,
        "n": n,
        "throughput_n": done,
    }


def _raw_echo(curve: bool, n: int, size: int = 400) -> list[float]:
    """Round trips of a bare DEALER -> ROUTER echo: the transport's own cost, without the protocol."""
    import zmq

    ctx = zmq.Context()
    router, dealer = ctx.socket(zmq.ROUTER), ctx.socket(zmq.DEALER)
    for sock in (router, dealer):
        sock.linger = 0
    if curve:
        server_pub, server_sec = zmq.curve_keypair()
        client_pub, client_sec = zmq.curve_keypair()
        router.curve_secretkey, router.curve_publickey, router.curve_server = server_sec, server_pub, True
        dealer.curve_secretkey, dealer.curve_publickey, dealer.curve_serverkey = (
            client_sec,
            client_pub,
            server_pub,
        )
    port = router.bind_to_random_port("tcp://127.0.0.1")
    dealer.connect(f"tcp://127.0.0.1:{port}")

    def echo() -> None:
        for _ in range(n + 20):
            router.send_multipart(router.recv_multipart())

    t = threading.Thread(target=echo, daemon=True)
    t.start()
    payload = b"x" * size
    out = []
    for i in range(n + 20):
        t0 = time.perf_counter()
        dealer.send(payload)
        dealer.recv()
        if i >= 20:
            out.append(time.perf_counter() - t0)
    t.join(5)
    router.close(0)
    dealer.close(0)
    ctx.term()
    return out


def run_bench(n: int = 2000, throughput_n: int = 5000) -> str:
    """Both modes; returns Markdown tables."""
    rows = []
    with tempfile.TemporaryDirectory() as root:
        for insecure in (False, True):
            r = _one_mode(f"{root}/{'plain' if insecure else 'curve'}", insecure, n, throughput_n)
            rows.append((("off (insecure)" if insecure else "on"), r))
    raw = {curve: _raw_echo(curve, n) for curve in (True, False)}
    lines = [
        "| CURVE | round trip p50 | p99 | mean | commands/s (8 callers) |",
        "|---|---|---|---|---|",
    ]
    for label, r in rows:
        lines.append(
            f"| {label} | {r['p50_ms']:.2f} ms | {r['p99_ms']:.2f} ms | {r['mean_ms']:.2f} ms "
            f"| {r['per_s']:.0f} |"
        )
    lines.append(
        f"\n{rows[0][1]['n']} round trips per mode, "
        f"{rows[0][1]['throughput_n']} commands in the throughput run."
    )
    lines += [
        "",
        "| bare ZMQ echo (400 B, one process) | p50 | p99 | mean |",
        "|---|---|---|---|",
    ]
    for curve, values in raw.items():
        lines.append(
            f"| CURVE {'on' if curve else 'off'} | {_percentile(values, 0.5) * 1e6:.0f} us | "
            f"{_percentile(values, 0.99) * 1e6:.0f} us | {statistics.fmean(values) * 1e6:.0f} us |"
        )
    return "\n".join(lines)
