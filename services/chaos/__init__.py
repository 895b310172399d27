"""The chaos campaign (``make chaos``): fuzz every decoder of a live stack, kill -9 each service mid-work,
and corrupt model files; a table of tried / survived / lost in results/chaos/REPORT.md and results.json."""
