"""The robot side's bound on a command's age: nao_client never trusts the controller's deadline alone.

A command carries ``issued_at`` and ``deadline`` (wall-clock seconds, set by the controller).
nao_client runs it only while all of these hold, so a command replayed or held back for days, or
one whose sender asks for a far deadline, never moves a robot:

- ``issued_at`` is not further in nao_client's future than ``max_clock_skew_ms``;
- ``deadline - issued_at`` is at most ``command_ttl_ms`` (nao_client's own setting);
- ``deadline`` has not passed, so nothing starts more than ``command_ttl_ms`` after it was issued.

Example:
    >>> refuse_late(issued_at=0.0, deadline=1e7, now=100.0, ttl_ms=5000, skew_ms=2000)[0]
    'ttl_exceeded'
"""

from __future__ import annotations

# JSON round trips and ``issued + ttl`` sums may differ from the exact ttl in the last bits
_FLOAT_SLACK_S = 0.001


def refuse_late(
    *, issued_at: float, deadline: float, now: float, ttl_ms: int, skew_ms: int
) -> tuple[str, str] | None:
    """(reason code, detail) when a command must not start at ``now``, else None."""
    ahead = issued_at - now
    if ahead > skew_ms / 1000:
        return "clock_skew", (
            f"issued {ahead:.3f} s in nao_client's future (allowed {skew_ms} ms); "
            "synchronize the clocks (NTP)"
        )
    span = deadline - issued_at
    if span > ttl_ms / 1000 + _FLOAT_SLACK_S:
        return "ttl_exceeded", (
            f"deadline {span:.3f} s after issued_at; nao_client runs a command at most "
            f"bridge.command_ttl_ms = {ttl_ms} ms after it was issued (the controller's config must not ask "
            "for more)"
        )
    if now > deadline:
        return "expired", f"deadline passed {now - deadline:.3f} s ago (issued {now - issued_at:.3f} s ago)"
    return None
