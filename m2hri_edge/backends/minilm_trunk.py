"""The lower layers two MiniLM encoders share (the coordinator's embedder and the trained addressee model laid
over it): how many they are, and their outputs for the last few texts, computed once for both."""

from __future__ import annotations

import concurrent.futures
import re
import threading
from collections import OrderedDict
from collections.abc import Callable, Mapping

import numpy as np


class Trunk:
    """The output of the lower ``depth`` layers for the last few texts embedded alone, shared by an encoder
    and its branch; a text that one of them is computing is waited for, not computed twice."""

    def __init__(self, depth: int, size: int = 32) -> None:
        self.depth = depth
        self.size = size
        self._outputs: OrderedDict[bytes, concurrent.futures.Future[np.ndarray]] = OrderedDict()
        self._lock = threading.Lock()

    def hidden(self, ids: np.ndarray, compute: Callable[[], np.ndarray]) -> np.ndarray:
        """The shared layers' output for one text's (1, length) ``ids``: ``compute()``'s, computed once."""
        key = ids.tobytes()
        mine: concurrent.futures.Future[np.ndarray] = concurrent.futures.Future()
        with self._lock:
            found = self._outputs.get(key)
            if found is not None:
                self._outputs.move_to_end(key)
            else:
                self._outputs[key] = mine
                while len(self._outputs) > self.size:
                    self._outputs.popitem(last=False)
        if found is not None:
            try:
                return found.result()
            except Exception:  # noqa: BLE001 - the other encoder's pass failed: this one computes its own
                return compute()
        try:
            x = compute()
        except BaseException as exc:
            with self._lock:
                self._outputs.pop(key, None)
            mine.set_exception(exc)
            raise
        x.setflags(write=False)  # read by both encoders
        mine.set_result(x)
        return x


_LAYER_NAME = re.compile(r"(?:bert\.)?encoder\.layer\.(\d+)\.")


def lowest_overridden(overrides: Mapping[str, np.ndarray], n_layers: int) -> int:
    """The index of the lowest layer ``overrides`` changes (0 when they change the embeddings): the layers
    below it are the folder's own."""
    lowest = n_layers
    for name in overrides:
        found = _LAYER_NAME.match(name)
        if found is None:
            return 0
        lowest = min(lowest, int(found.group(1)))
    return lowest
