"""Messages of the sim only (the real rig has no equivalent): loading a stimulus into the world."""

from __future__ import annotations

from edgetrace.shared.messages import Message

MAX_SPEC_CHARS = 1_000_000
SET_STIMULUS_MAX_BYTES = 4 * MAX_SPEC_CHARS + 4096
"""Payload limit of sim/stimulus (3.8 MiB): MAX_SPEC_CHARS characters of up to 4 UTF-8 bytes, plus framing."""
MAX_SENSOR_CHARS = 64


class SetStimulus(Message):
    """Load a stimulus: a built-in name (circle, flower, foam_brick, banana), a procedural one (star:SEED,
    polygon:SEED, shape:SEED), a user stimulus's JSON text, or "none" for an empty world; ``seed`` restarts
    every random draw of the sim; ``sensor`` (default, random:SEED or a named profile) changes the sensor,
    empty keeps the one in force. Replied with Truth."""

    stimulus: str
    seed: int = 0
    sensor: str = ""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.stimulus.strip():
            raise ValueError("stimulus must name a built-in, hold a JSON stimulus, or be 'none'")
        if len(self.stimulus) > MAX_SPEC_CHARS:
            size = len(self.stimulus)
            raise ValueError(f"stimulus must be at most {MAX_SPEC_CHARS} characters; got {size}")
        if not 0 <= self.seed < 2**63:
            raise ValueError(f"seed must be in [0, 2**63); got {self.seed}")
        if len(self.sensor) > MAX_SENSOR_CHARS:
            raise ValueError(f"sensor must be at most {MAX_SENSOR_CHARS} characters; got {len(self.sensor)}")
