"""The ``proxmap`` command: one verb module per subcommand, argparse here, logic in the library.

Each verb module has ``HELP`` (one line), ``add_arguments(parser)`` and ``main(args) -> int``.
Verbs raise ``CliError`` (or a library's own error type) for bad files and arguments; the
dispatcher turns those into one ``proxmap <verb>: error: ...`` line and exit code 2.
"""


class CliError(Exception):
    """A user-facing failure: bad argument, missing or unreadable file. One line, exit 2."""


def ros_init(args=None) -> None:
    """``rclpy.init`` for a verb: ROS arguments only, and no rclpy signal handlers.

    ``proxmap`` handles SIGINT and SIGTERM itself (``cli.main``): rclpy's handler would shut the
    context down under the running verb, which then fails on a dead publisher ("publisher's
    context is invalid") instead of unwinding. And rclpy would read ``sys.argv`` without
    ``args``, taking the verb's own ``A:=B`` arguments for deprecated remap rules.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(
        args=list(args) if args is not None else [], signal_handler_options=SignalHandlerOptions.NO
    )
