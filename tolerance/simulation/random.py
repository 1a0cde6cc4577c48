"""Random blocks: the definition of a seed's random numbers (methods §6).

Randomness is organised in fixed-size random blocks of :data:`~tolerance.quantities.RNG_BLOCK` rotors.
Block ``b`` draws its numbers from ``SeedSequence(seed, spawn_key=(b,))`` with PCG64,
always in the same order: per rotor the six fixed-part pose normals x_F, y_F, z_F, α_F,
β_F, γ_F (one per axis of :data:`~tolerance.quantities.FIXED_PART_AXES`), then one normal
per drive source of the rig (:func:`draw_order`). A
rotor's numbers therefore depend only on the seed and its index, never on how many
rotors are processed at once or by how many workers or threads.
"""

from __future__ import annotations

import numpy as np

from ..quantities import FIXED_PART_AXES, RNG_BLOCK

__all__ = ["RNG_BLOCK", "N_POSE_NORMALS", "BIT_GENERATOR", "SEEDING", "block_normals",
           "fill_normals", "fill_blocks", "draw_order"]

#: The fixed-part pose normals drawn first for each rotor, one per axis.
N_POSE_NORMALS = len(FIXED_PART_AXES)
BIT_GENERATOR = "PCG64"
SEEDING = "SeedSequence(seed, spawn_key=(block,))"


def draw_order(drive_sources) -> list[str]:
    """Names of a rotor's random numbers in draw order: the fixed-part pose normals ``x_F`` …
    ``gamma_F``, then the drive sources."""
    return [*(f"{axis}_F" for axis in FIXED_PART_AXES), *drive_sources]


def block_normals(seed: int, block: int, n_rotors: int, n_columns: int) -> np.ndarray:
    """Standard normals of random block ``block``: ``(n_rotors, n_columns)``.

    ``n_rotors ≤ RNG_BLOCK``; a shorter block is a prefix of the full one.
    """
    return fill_normals(seed, block, np.empty((n_rotors, n_columns)))


def fill_normals(seed: int, block: int, out: np.ndarray) -> np.ndarray:
    """:func:`block_normals` of block ``block`` written into ``out`` (C-contiguous
    ``(n_rotors, n_columns)``), the same numbers in the same order."""
    ss = np.random.SeedSequence(seed, spawn_key=(block,))
    return np.random.Generator(np.random.PCG64(ss)).standard_normal(out.shape, out=out)


def fill_blocks(seed: int, first: int, last: int, samples: int, n_columns: int) -> tuple[int, np.ndarray]:
    """Normals of rotors ``[first·RNG_BLOCK, min(samples, last·RNG_BLOCK))``: ``(lo, z)``."""
    lo, hi = first * RNG_BLOCK, min(samples, last * RNG_BLOCK)
    z = np.empty((hi - lo, n_columns))
    for b in range(first, last):
        fill_normals(seed, b, z[b * RNG_BLOCK - lo : min(hi, (b + 1) * RNG_BLOCK) - lo])
    return lo, z
