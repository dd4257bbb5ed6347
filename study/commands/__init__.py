"""One module per `study` subcommand.

Each module defines ``HELP`` (one line, a string literal), ``add_arguments(parser)`` and
``run(args) -> int``, and imports the layers it needs at module level. ``study --help`` reads each
``HELP`` from the module's source without importing the module (so the listing loads no numpy,
scipy or pandas); running a command imports that command's module only. A new subcommand is a new
file here: the CLI discovers it.
"""
