"""The message of the benchmark echo queryable (``edgetrace/@v1/bench/{name}``, ``edgetrace bench``)."""

from __future__ import annotations

from edgetrace.shared.messages import Array, Message, finite_array
from edgetrace.shared.rig_messages import N_TAXELS


class TaxelsEcho(Message):
    """254 float64 taxels: what one tap costs on the wire (the echo replies with them negated)."""

    taxels: Array

    def __post_init__(self) -> None:
        super().__post_init__()
        finite_array(self.taxels, "taxels", shape=(N_TAXELS,))
