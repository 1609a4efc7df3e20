"""Atomic file writes and parquet tables.

Every write goes to a hidden temporary file in the target's directory, is
flushed to disk and then renamed over the target (``os.replace``), so a reader
or a rerun after ``kill -9`` sees either the old file or the whole new one,
never a torn one. Hidden names (leading ``.``) are skipped by parquet dataset
readers, so a stray temporary file never enters a table.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

TMP_SUFFIX = ".tmp"


def temp_path(path: Path) -> Path:
    """The temporary name :func:`atomic_write` uses for ``path``."""
    return path.with_name(f".{path.name}.{os.getpid()}{TMP_SUFFIX}")


def atomic_write(path, write) -> None:
    """Call ``write(binary_file)`` on a temporary file, then rename it to ``path``."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_bytes(path, data: bytes) -> None:
    """Atomically write ``data`` to ``path``."""
    atomic_write(path, lambda f: f.write(data))


def write_json(path, obj) -> None:
    """Atomically write ``obj`` as indented JSON."""
    write_bytes(path, (json.dumps(obj, indent=2) + "\n").encode())


def read_json(path):
    with open(path) as f:
        return json.load(f)


def write_parquet(path, df: pd.DataFrame) -> None:
    """Atomically write ``df`` (its index dropped) as one parquet file."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    atomic_write(path, lambda f: pq.write_table(table, f))


def remove_temporaries(directory) -> int:
    """Delete the temporary files a killed writer left in ``directory``; returns how many."""
    stale = list(Path(directory).glob(f".*{TMP_SUFFIX}"))
    for p in stale:
        p.unlink(missing_ok=True)
    return len(stale)
