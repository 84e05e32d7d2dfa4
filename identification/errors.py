"""The errors of the identification package."""


class DataError(ValueError):
    """A bad experiment file or record; the message names file, row and field."""
