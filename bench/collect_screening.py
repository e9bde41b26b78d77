"""What screening a weak expert's attempts without rendering saves (harness/data/collect.py,
`screens_attempts`): one collection with every attempt rendered, one screened, in this one run, on the
same layouts. Prints both times, their ratio and whether the two stores hash the same; asserts nothing.

    python bench/collect_screening.py [--suite adroit] [--task pen] [--demos 3] [--image-size 84x84]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from harness import registry
from harness.data.collect import collect


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--suite", default="adroit")
    parser.add_argument("--task", default="pen")
    parser.add_argument("--demos", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--image-size", default="84x84")
    args = parser.parse_args()
    suite = registry.get("suites", args.suite)()
    size = tuple(int(side) for side in args.image_size.split("x"))
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for screen in (False, True):
            results[screen] = collect(suite, args.task, args.demos, args.seed, Path(tmp) / f"{screen}.zarr",
                                      image_size=size, screen=screen, progress=False)
    for screen, result in results.items():
        print(f"{'screened' if screen else 'rendered'}: {result.seconds:6.1f} s for {result.stats.successes} demos "
              f"from {result.stats.attempts} attempts, hash {result.content_hash[:12]}")
    print(f"every attempt rendered / screened: {results[False].seconds / results[True].seconds:.2f}x; "
          f"same store: {results[False].content_hash == results[True].content_hash}")


if __name__ == "__main__":
    main()
