"""Experiments run in process: the paper's tables, Table I's offline test, and quick local runs.

Unlike the coordinator service (which reaches the rig and the model only over the bus), experiments may
use the simulator, the pin extractor and the model directly, in one process or in worker processes.
"""
