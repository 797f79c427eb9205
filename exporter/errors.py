"""The exporter's one error: a command cannot go on, and the message says why.

Library code raises it (never SystemExit); ``python -m exporter`` prints it and exits with status 2.
"""

from __future__ import annotations


class ExporterError(Exception):
    """A dataset, run, bundle or option that a command cannot use."""
