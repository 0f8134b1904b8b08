"""Finished answers of one served model, kept for repeated queries (least recently used out).

Every :class:`~ratheal.cli.serve.holder.Served` model owns one :class:`AnswerCache`: a model
swap starts with an empty one, so a cached answer is always one its own model computed. The
answers are deterministic functions of the model and the validated query, so a repeated query
(the page's CSV link, a script polling a scenario) gets the same bytes without the computation.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Hashable

__all__ = ["AnswerCache", "CACHE_ENTRIES"]

#: Answers kept per served model (a one-scenario answer on the default days is about 7 kB).
CACHE_ENTRIES = 2048


class AnswerCache:
    """A bounded map from a query key to its encoded answer, least recently used out.

    Parameters
    ----------
    size : int
        Most entries kept (0: keep nothing).
    """

    def __init__(self, size: int = CACHE_ENTRIES) -> None:
        self.size = size
        self._entries: OrderedDict[Hashable, bytes] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, key: Hashable) -> bytes | None:
        """The answer stored for ``key``, or None."""
        with self._lock:
            answer = self._entries.get(key)
            if answer is None:
                self.misses += 1
                return None
            self._entries.move_to_end(key)
            self.hits += 1
            return answer

    def put(self, key: Hashable, answer: bytes) -> None:
        """Store ``answer`` for ``key`` (dropping the least recently used beyond the size)."""
        if self.size <= 0:
            return
        with self._lock:
            self._entries[key] = answer
            self._entries.move_to_end(key)
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)

    def __len__(self) -> int:
        return len(self._entries)
