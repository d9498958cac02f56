"""How compute time becomes simulated time, for planning and prediction alike."""

from __future__ import annotations

from dataclasses import dataclass

LATENCY_KINDS = ("zero", "measured", "fixed")


@dataclass(frozen=True)
class LatencyModel:
    """How compute time (planning or prediction) becomes simulated time.

    ``measured`` (the default) charges the wall-clock time the computation took on this
    machine; ``zero`` charges nothing (an infinitely fast computer); ``fixed`` charges
    ``fixed_s`` seconds per computation. The episode rounds charged planning time to whole
    control steps, carrying the remainder to the next cycle.
    """

    kind: str = "measured"
    fixed_s: float = 0.1

    def __post_init__(self) -> None:
        if self.kind not in LATENCY_KINDS:
            raise ValueError(f"latency must be one of {LATENCY_KINDS}, got {self.kind!r}")
        if self.fixed_s < 0:
            raise ValueError("fixed latency must be >= 0 seconds")

    def charge(self, compute_s: float) -> float:
        return {"zero": 0.0, "measured": compute_s, "fixed": self.fixed_s}[self.kind]
