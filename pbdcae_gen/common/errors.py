"""The one error type the CLI turns into a one-line message and exit code 2."""


class PbdcaeError(Exception):
    """User-facing error: the message names the file/layer/field and what was expected."""
