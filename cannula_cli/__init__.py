"""cannula: design and analysis of concentric-tube robots (active cannulas)."""

__version__ = "0.4.0"
