"""The learning layer's error type, importable without torch (``cli.main`` catches it)."""

__all__ = ["CheckpointError"]


class CheckpointError(Exception):
    """A model file is missing, truncated, not a checkpoint, or does not fit its own config."""
