"""User-facing errors: the CLI prints their message as one sentence and exits non-zero."""


class StudyError(Exception):
    """Bad input or a refused operation, explained in one sentence (no traceback)."""

    exit_code = 2
