"""Command-line interface (``moghs``)."""
