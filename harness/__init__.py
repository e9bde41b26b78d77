"""h3dp-bench harness: suites, demo store, collection, training, evaluation and reports."""

from harness import gl as _gl

__version__ = "0.1.0"

# Any MuJoCo import after this one (simulators, experts) gets a headless backend unless the user chose one.
_gl.ensure_backend()
