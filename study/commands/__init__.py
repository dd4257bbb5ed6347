"""One module per `study` subcommand.

Each module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``. It
imports only the standard library at module level so that ``study --help`` stays fast; the work
is imported inside ``run``. A new subcommand is a new file here: the CLI discovers it.
"""
