"""The ingest error hierarchy: one base type, one subclass per module family.

The CLI turns any ``IngestError`` into one line on stderr and exit code 2; the server turns it
into a 4xx (or a failed job) with the same message.
"""


class IngestError(Exception):
    """Base of every error ingest raises on bad input or an unsupported request."""


class UnsupportedInputError(IngestError):
    """The file is not a format ingest reads (the message names what was expected)."""


class ProjectionError(IngestError):
    """A CRS, datum or zone that reprojection cannot handle (the message names it)."""
