"""The one error type the CLI (and every script under scripts/) turns into a single clear line and a
non-zero exit."""

from __future__ import annotations

import sys
from collections.abc import Callable


class HarnessError(Exception):
    """A user-facing failure: bad input, missing dependency, corrupt data. The message is the fix."""


def run_reporting_errors(main: Callable[[], None]) -> None:
    """Run a script's `main`: a HarnessError is one `error:` line on stderr and exit 2, as in `harness`."""
    try:
        main()
    except HarnessError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
