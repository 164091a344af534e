"""Errors of the bag subpackage."""


class BagError(Exception):
    """A bag cannot be read or written; the message names the file and the problem."""
