"""One exception root for the bench app; configuration errors come from :mod:`drivers.yamlconfig`."""
from __future__ import annotations

from drivers.yamlconfig import ConfigError


class BenchError(Exception):
    """Root of the bench app's own errors."""


class SafetyTrip(BenchError):
    """A safety condition stopped the run; ``reason`` is a short machine-readable key."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"safety trip: {reason}: {detail}")
        self.reason = reason
        self.detail = detail


class RunInterrupted(BenchError):
    """Ctrl-C or SIGTERM arrived; the run was brought to a safe stop."""


__all__ = ["BenchError", "ConfigError", "RunInterrupted", "SafetyTrip"]
