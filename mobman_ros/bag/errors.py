"""Exceptions of the bag subpackage."""


class BagError(Exception):
    """A bag cannot be read or written, or a message type is unknown."""
