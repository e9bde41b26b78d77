"""The one error type the CLI turns into a single clear line and a non-zero exit."""


class HarnessError(Exception):
    """A user-facing failure: bad input, missing dependency, corrupt data. The message is the fix."""
