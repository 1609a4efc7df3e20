"""The compile time JAX recorded for each program of a persistent compilation cache.

    python benchmarks/cache_compile_times.py DIR

Each entry of JAX's persistent cache (``DIR/<name>-<hash>-cache``) is compressed (zstandard
where it is installed, else zlib) and starts with the program's compile time in whole wall
seconds, a 4-byte big-endian integer (``jax._src.compilation_cache``). Prints the programs
longest first and their count and total. A test run's cache is ``jax-cache`` in its pytest
base temporary directory (``tests/conftest.py``, ``compilation_cache``).
"""

import sys
import zlib
from pathlib import Path


def _decompress(data: bytes) -> bytes:
    try:
        import zstandard
    except ImportError:
        return zlib.decompress(data)
    return zstandard.ZstdDecompressor().decompress(data)


def compile_times(cache_dir) -> list[tuple[int, str]]:
    """``(seconds, program name)`` of every entry of ``cache_dir``, longest first."""
    rows = []
    for path in Path(cache_dir).glob("*-cache"):
        rows.append((int.from_bytes(_decompress(path.read_bytes())[:4], "big"), path.name.split("-")[0]))
    return sorted(rows, reverse=True)


def main() -> int:
    rows = compile_times(sys.argv[1])
    for seconds, name in rows:
        print(f"{seconds:5d} s  {name}")
    print(f"{len(rows)} programs, {sum(s for s, _ in rows)} s of compiling")
    return 0


if __name__ == "__main__":
    sys.exit(main())
