"""The paper's own numbers (Stone, Lepora, Barton), to print beside
ours. These are THE PAPER'S figures, never results of this code."""

from __future__ import annotations

# Table I: lines -> (r mean mm, r SD, φ mean, φ SD, anomalies r, anomalies φ)
PAPER_TABLE_I: dict[int, tuple[float, float, float, float, int, int]] = {
    1: (1.02, 1.56, 1.05, 1.29, 7, 3),
    3: (0.48, 0.70, 0.17, 0.32, 1, 6),
    5: (0.48, 0.62, 0.13, 0.21, 2, 2),
}

# Table II: circle, 21 taps per line: step mm -> (mean mm, SD mm, lines of data)
PAPER_CIRCLE_STEPS: dict[float, tuple[float, float, int]] = {
    5.0: (0.72, 0.39, 1),
    10.0: (0.47, 0.42, 1),
    15.0: (1.33, 0.63, 3),
    20.0: (1.07, 0.53, 1),
}

# Table III: circle, 5 mm step: taps per line -> (mean mm, SD mm)
PAPER_CIRCLE_TAPS: dict[int, tuple[float, float]] = {
    21: (0.72, 0.39),
    11: (0.74, 0.42),
    6: (1.10, 0.47),
}

# Other online results, in words
PAPER_OTHER: dict[str, str] = {
    "flower": "completed at 5 and 10 mm steps; 4 lines of data needed at 10 mm",
    "brick": "completed at 10 mm; at most 106 taps (5 lines) in the model over brick and banana",
    "banana": "completed at 10 mm; at most 106 taps (5 lines) in the model over brick and banana",
}
PAPER_MAX_MODEL_TAPS = 106
