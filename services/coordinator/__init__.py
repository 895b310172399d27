"""The coordinator: the contour-following policy of the paper, run records, scoring, plots, experiments."""
