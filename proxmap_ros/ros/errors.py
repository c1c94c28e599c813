"""The runtime layer's own error, importable without rclpy (the CLI reports it cheaply)."""


class StartupError(Exception):
    """A node cannot start (bad parameter combination, unreadable model...): one line, exit 2."""
