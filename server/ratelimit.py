"""Per-client token buckets for write requests (POST, DELETE): 429 when a client's bucket is empty."""
from __future__ import annotations

import threading
import time


class RateLimiter:
    """``burst`` requests at once per client, refilled at ``rate`` per second.

    The table of clients is bounded (``max_clients``): the least recently seen are forgotten first,
    so a flood of addresses cannot grow memory without limit.
    """

    def __init__(self, burst: int, rate: float, max_clients: int = 10_000):
        self.burst = float(burst)
        self.rate = float(rate)
        self.max_clients = max_clients
        self._buckets: dict[str, tuple[float, float]] = {}  # client -> (tokens, last time)
        self._lock = threading.Lock()

    def allow(self, client: str, now: float | None = None) -> tuple[bool, float]:
        """Take one token for ``client``: (allowed, seconds until the next token when refused)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            tokens, last = self._buckets.pop(client, (self.burst, now))
            tokens = min(self.burst, tokens + (now - last) * self.rate)
            allowed = tokens >= 1.0
            if allowed:
                tokens -= 1.0
            self._buckets[client] = (tokens, now)  # re-inserted last: dict order is recency order
            if len(self._buckets) > self.max_clients:
                del self._buckets[next(iter(self._buckets))]
        wait = 0.0 if allowed else (1.0 - tokens) / self.rate if self.rate > 0 else float("inf")
        return allowed, wait
