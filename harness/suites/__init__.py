"""Suites: simulator adapters behind one observation/action interface (see `base.py`)."""
