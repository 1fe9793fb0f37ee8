"""Process-wide caches of the values the task choice computes with the active model.

Each holds values of one model version at a time (a new version empties it) and is bounded (least
recently used first out); they are shared by the web service's threads, hence locked.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Any


class VersionCache:
    """A bounded LRU of values computed with one model version; a new version empties it."""

    def __init__(self, maxsize: int) -> None:
        self.maxsize = maxsize
        self.version: Any = None
        self._data: OrderedDict[Any, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, version: Any, key: Any) -> Any:
        with self._lock:
            if version != self.version or key not in self._data:
                return None
            self._data.move_to_end(key)
            return self._data[key]

    def put(self, version: Any, key: Any, value: Any) -> None:
        with self._lock:
            if version != self.version:
                self.version = version
                self._data.clear()
            self._data[key] = value
            while len(self._data) > self.maxsize:
                self._data.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self.version = None
            self._data.clear()


sentence_scores = VersionCache(maxsize=100_000)  # (annotation id, sentence) -> (log P, n)
model_sentences = VersionCache(maxsize=20_000)  # (clip sha256, frames | None) -> text | ""
clip_perplexity = VersionCache(maxsize=200_000)  # (clip id, annotations_rev) -> (L_c,)


def clear_caches() -> None:
    """Forget every cached value (tests; a process that swaps models by hand)."""
    sentence_scores.clear()
    model_sentences.clear()
    clip_perplexity.clear()
