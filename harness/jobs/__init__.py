"""Running jobs: one run end to end (runner), the grid of runs (grid) and where it executes (backends)."""

BACKENDS = ("local", "ray")
