"""Demonstrators: scripted, motion-planned and RL experts. They never import policies."""
