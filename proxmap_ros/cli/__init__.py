"""The ``proxmap`` command: one verb module per subcommand, argparse here, logic in the library.

Each verb module has ``HELP`` (one line), ``add_arguments(parser)`` and ``main(args) -> int``.
Verbs raise ``CliError`` (or a library's own error type) for bad files and arguments; the
dispatcher turns those into one ``proxmap <verb>: error: ...`` line and exit code 2.
"""


class CliError(Exception):
    """A user-facing failure: bad argument, missing or unreadable file. One line, exit 2."""
