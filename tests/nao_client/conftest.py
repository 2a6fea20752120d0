"""nao_client tests run from a checkout: make the repo importable."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))


def eventually(predicate: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    """Polls ``predicate`` for at most ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()
