"""The coordinator: the contour-following policy of the paper, its run record, scoring, plots and the experiments."""
