"""When the local launcher restarts a service that died, as compose's ``restart: unless-stopped`` does:
after a short delay that doubles with each restart, and not more than a number of times a minute (a
service that keeps dying is a fault to report, not to hide)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from edgetrace.shared.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class RestartPolicy:
    """``max_restarts`` within ``window_s`` seconds (0 = never restart); the n-th restart in the window
    waits ``first_delay_s * 2**(n-1)``, at most ``max_delay_s``."""

    max_restarts: int = 5
    window_s: float = 60.0
    first_delay_s: float = 0.5
    max_delay_s: float = 30.0

    def __post_init__(self) -> None:
        if self.max_restarts < 0:
            raise ConfigError(f"max_restarts must be 0 or more; got {self.max_restarts}",
                              field="max_restarts")
        if self.window_s <= 0 or self.first_delay_s < 0 or self.max_delay_s < self.first_delay_s:
            raise ConfigError(
                f"restart window must be > 0 and 0 <= first delay <= max delay; got window {self.window_s}, "
                f"delays {self.first_delay_s}..{self.max_delay_s}",
                field="restart",
            )

    def recent(self, restarts: Sequence[float], now: float) -> int:
        """How many of the ``restarts`` (monotonic times) fall within the window ending ``now``."""
        return sum(1 for t in restarts if now - t < self.window_s)

    def allows(self, restarts: Sequence[float], now: float) -> bool:
        """True if one more restart stays within the limit."""
        return self.recent(restarts, now) < self.max_restarts

    def delay(self, restarts: Sequence[float], now: float) -> float:
        """Seconds to wait before the next restart."""
        return min(self.first_delay_s * 2 ** self.recent(restarts, now), self.max_delay_s)
