"""Chunks of points for the E-step and the products, so that memory does not grow with N."""

from __future__ import annotations

from collections.abc import Iterator

# Bytes of the largest per-chunk temporaries of the products (two (U_c, (d + 1) K, P d) arrays).
CHUNK_BYTES = 8 * 2**20
MIN_POINTS = 256


def points_per_chunk(n_components: int, n_frames: int, dim: int) -> int:
    """Points per chunk so that the products' temporaries stay near ``CHUNK_BYTES``."""
    per_point = 2 * 8 * (dim + 1) * n_components * n_frames * dim
    return max(MIN_POINTS, CHUNK_BYTES // per_point)


# Bytes of the M-step's per-chunk temporaries (two (K, n, d) arrays), small enough for the cache.
STATISTICS_CHUNK_BYTES = 2**20


def statistics_points_per_chunk(n_components: int, dim: int) -> int:
    """Points per chunk of the M-step's weighted statistics (``evidence.weighted_frame_statistics``)."""
    return max(MIN_POINTS, STATISTICS_CHUNK_BYTES // (2 * 8 * n_components * dim))


def chunk_slices(n_points: int, size: int) -> Iterator[slice]:
    """Consecutive slices of at most ``size`` points covering ``0..n_points - 1``."""
    for start in range(0, n_points, size):
        yield slice(start, min(start + size, n_points))
