"""Visuomotor policies (H3DP and baselines). Pure models: no simulators, files or harness imports."""
