"""Exports of a design for the workshop: printable whegs (``whegs``)."""
