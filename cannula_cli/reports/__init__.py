"""Markdown reports and matplotlib figures, fed by result objects."""
