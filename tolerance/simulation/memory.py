"""A memory guard: estimate what a run will allocate before it allocates it.

The estimate covers the working memory of the chunks in flight (chunk × workers, which
grows with the measuring points), the per-block summaries and the second pass of the
streaming statistics (methods §7.8), the per-rotor outputs if they are kept in memory
(samples kept by ``run_study`` without a samples writer, or a run small enough that its
first pass keeps them for the second, :data:`~tolerance.simulation.monte_carlo.CACHE_BYTES`)
and the measuring points. A run that writes its samples file block by block, or keeps no
samples, needs memory that does not grow with the rotors but for the summaries
(about 100 B per random block of 4096 rotors and mode). A run that needs more than the
limit — ``max_memory``, or by default 80 % of the memory the machine has available — is
refused with one line that says how much it needs and which options reduce it.
"""

from __future__ import annotations

import os

from ..errors import ToleranceError
from ..statistics.block_summary import SUMMARY_BYTES_PER_BLOCK
from .random import RNG_BLOCK

__all__ = ["CACHE_BYTES", "CACHED_BYTES_PER_ROTOR_MODE", "run_bytes", "design_bytes", "available_bytes", "check_memory", "parse_size", "MemoryLimitError"]

#: Working bytes per rotor in a chunk, beyond the measuring points, per engine (measured with
#: tracemalloc on the paper study: numba 6–7 MiB, NumPy about 95 MiB per 16,384-rotor chunk).
CHUNK_BYTES_PER_ROTOR = {"numba": 450, "numpy": 6500}
#: Bytes per rotor, mode and measuring point of the gap arrays of the NumPy engine (the numba engine
#: keeps one row of gaps per work set, whatever the chunk).
POINT_BYTES = 3 * 8
#: Bytes per rotor and mode kept: max(Δ), σ(Δ) (float64) and the in-limits flag.
OUTPUT_BYTES = 17
#: Bytes per rotor and mode while the samples file is written from the outputs kept in memory
#: (the frame, the writer's buffers): measured about 480 B per rotor for 5 modes.
FRAME_BYTES = 80
#: A run whose per-rotor max(Δ) and σ(Δ) take at most this many bytes keeps them in memory during the
#: first pass, so that its second pass reads them instead of simulating again (methods §7.8).
CACHE_BYTES = 64 * 2**20
#: Bytes per rotor and mode of those kept values (max(Δ), σ(Δ) float64, the in-limits flag).
CACHED_BYTES_PER_ROTOR_MODE = 17
#: Bytes per mode of the two merged histograms: 4096 bins per octave over the ~24 octaves a gap
#: index spans at most in practice (int64), with the chunk's sparse copy.
HISTOGRAM_BYTES = 2 * 2 * 4096 * 24 * 8
#: Share of a series' values the second pass keeps: the bins of ~14 ranks, each bin 2⁻¹² wide
#: relative to its values (measured: 0.035 % of the values at 2·10⁷ rotors of the paper study), with room.
SECOND_PASS_SHARE = 0.002


class MemoryLimitError(ToleranceError, MemoryError):
    """A run would need more memory than the limit allows."""


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB" if n >= 2**30 else f"{n / 2**20:.3g} MiB"


def parse_size(text: str) -> int:
    """``"8G"``, ``"512M"``, ``"2.5GiB"``, ``"1000000"`` (bytes) → bytes; ValueError otherwise."""
    t = str(text).strip().upper().removesuffix("IB").removesuffix("B")
    factor = {"K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}.get(t[-1:], 1)
    number = t[:-1] if t[-1:] in "KMGT" and t[-1:] else t
    try:
        value = float(number) * factor
    except ValueError:
        raise ValueError(f"must be a size such as 8G, 512M or a number of bytes; got {text!r}") from None
    if not value > 0 or value != value or value == float("inf"):
        raise ValueError(f"must be a positive size; got {text!r}")
    return int(value)


def available_bytes() -> int:
    """Memory available to a new allocation: MemAvailable (Linux), else the physical memory."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 2**34


def run_bytes(samples: int, modes: int, points: int, chunk_size: int, workers: int = 1,
              keep_samples: bool = True, engine: str = "numpy") -> int:
    """Bytes a Monte Carlo run of ``samples`` rotors in ``modes`` modes will need at its peak;
    ``keep_samples``: the per-rotor outputs are kept in memory and written from there."""

    chunk = min(int(chunk_size), int(samples))
    chunk = -(-chunk // 4096) * 4096  # whole random blocks
    per_rotor = CHUNK_BYTES_PER_ROTOR.get(engine, max(CHUNK_BYTES_PER_ROTOR.values()))
    per_point = POINT_BYTES if engine != "numba" else 0  # the compiled kernel keeps one row of gaps per thread
    working = max(1, int(workers)) * chunk * (per_rotor + modes * points * per_point)
    outputs = int(samples) * modes * OUTPUT_BYTES
    cached = keep_samples or int(samples) * modes * CACHED_BYTES_PER_ROTOR_MODE <= CACHE_BYTES
    kept = (outputs if cached else 0) + (int(samples) * modes * FRAME_BYTES if keep_samples else 0)
    in_flight = (max(1, int(workers)) + 1) * chunk * modes * OUTPUT_BYTES  # chunk results waiting to be merged
    summaries = -(-int(samples) // RNG_BLOCK) * modes * SUMMARY_BYTES_PER_BLOCK + modes * HISTOGRAM_BYTES
    second = int(SECOND_PASS_SHARE * int(samples)) * modes * 2 * 8 * 2  # the kept values and their sorted copy
    return working + kept + in_flight + summaries + second + int(points) * 4 * 8 * 4


def design_bytes(rows: int, columns: int, outputs: int) -> int:
    """Bytes of a design of ``rows`` × ``columns`` inputs and its ``outputs`` result arrays (float64, ×2 for
    the unit-cube copy)."""
    return int(rows) * (2 * int(columns) + int(outputs)) * 8


def check_memory(need: int, *, what: str, options: str, limit: int | None = None) -> int:
    """Refuse ``need`` bytes above ``limit`` (default 80 % of :func:`available_bytes`); returns ``need``."""
    cap = int(limit) if limit is not None else int(0.8 * available_bytes())
    if need > cap:
        source = "--max-memory" if limit is not None else "80 % of the memory available on this machine"
        raise MemoryLimitError(f"{what} would need about {_gib(need)} of memory, more than {_gib(cap)} ({source}); "
                               f"{options}")
    return need
