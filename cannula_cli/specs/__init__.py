"""Design and measurement files: Pydantic models, TOML/CSV loading, unit conversion.

Files use mm, degrees, GPa and 1/mm (docs/conventions.md); ``to_core`` converts them
once into the core's units (mm, rad, MPa).
"""
