"""Compiled kernels: numba, with its on-disk cache in a folder of this version's sources (``compile_cache``)."""

from __future__ import annotations

from .compile_cache import announce_if_cold, choose_folder

CACHE_FOLDER = choose_folder()
CACHE_COMPILED = CACHE_FOLDER is not None
announce_if_cold(CACHE_FOLDER)

from numba import njit  # noqa: E402  (after NUMBA_CACHE_DIR is settled: numba reads it once)

__all__ = ["njit", "CACHE_COMPILED", "CACHE_FOLDER"]
