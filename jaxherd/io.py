"""Atomic file writes and parquet tables, on a local disk or any pyarrow filesystem.

Every write goes to a hidden temporary file in the target's directory, is
flushed to disk and then renamed over the target (``os.replace``), so a reader
or a rerun after ``kill -9`` sees either the old file or the whole new one,
never a torn one. Hidden names (leading ``.``) are skipped by parquet dataset
readers, so a stray temporary file never enters a table.

A target named by a URL (``s3://bucket/dir``, ``gs://...``, ``file:///dir``:
anything :func:`pyarrow.fs.FileSystem.from_uri` understands) is a
:class:`FsPath`; its writes go to a hidden temporary object that is then moved
over the target. A plain path stays a :class:`pathlib.Path`.

``JAXHERD_FAULT_KILL_MID_WRITE=FILE`` kills a write half-way, for the tests
only (:data:`jaxherd.faults.KILL_MID_WRITE_ENV`). Nothing of jaxherd above
this module is imported here.
"""

from __future__ import annotations

import errno
import fnmatch
import json
import os
import shutil
import tempfile
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from jaxherd import faults

TMP_SUFFIX = ".tmp"


class FsPath:
    """A path on a pyarrow filesystem with the few :class:`pathlib.Path` methods sweeps use.

    Picklable (pyarrow filesystems are), so it can be sent to a worker on another host.

    Attributes:
      fs: the :class:`pyarrow.fs.FileSystem`.
      path: the path inside ``fs`` (e.g. ``bucket/dir`` for ``s3://bucket/dir``).
      text: the URL, as shown to the user.
    """

    def __init__(self, fs: pafs.FileSystem, path: str, text: str):
        self.fs, self.path, self.text = fs, path, text

    def __truediv__(self, name: str) -> FsPath:
        return FsPath(self.fs, f"{self.path.rstrip('/')}/{name}", f"{self.text.rstrip('/')}/{name}")

    def __str__(self) -> str:
        return self.text

    def __repr__(self) -> str:
        return f"FsPath({self.text!r})"

    @property
    def name(self) -> str:
        return self.path.rstrip("/").rsplit("/", 1)[-1]

    def with_name(self, name: str) -> FsPath:
        return FsPath(self.fs, f"{self.path.rstrip('/').rsplit('/', 1)[0]}/{name}",
                      f"{self.text.rstrip('/').rsplit('/', 1)[0]}/{name}")

    def _type(self):
        return self.fs.get_file_info(self.path).type

    def exists(self) -> bool:
        return self._type() != pafs.FileType.NotFound

    def is_dir(self) -> bool:
        return self._type() == pafs.FileType.Directory

    def iterdir(self) -> list:
        return [self / info.base_name for info in self.fs.get_file_info(pafs.FileSelector(self.path))]

    def glob(self, pattern: str) -> list:
        """Entries whose name matches ``pattern`` (no ``/`` or ``**``); none if the directory is missing."""
        infos = self.fs.get_file_info(pafs.FileSelector(self.path, allow_not_found=True))
        return [self / i.base_name for i in infos if fnmatch.fnmatchcase(i.base_name, pattern)]

    def mkdir(self, parents: bool = False, exist_ok: bool = False) -> None:
        if self.exists() and not exist_ok:
            raise FileExistsError(self.text)
        self.fs.create_dir(self.path, recursive=parents)

    def unlink(self, missing_ok: bool = False) -> None:
        try:
            self.fs.delete_file(self.path)
        except FileNotFoundError:
            if not missing_ok:
                raise


def location(target) -> Path | FsPath:
    """``target`` as a :class:`FsPath` if it is a URL (``scheme://...``), else as a :class:`Path`."""
    if isinstance(target, (Path, FsPath)):
        return target
    text = os.fspath(target)
    if "://" not in text:
        return Path(text)
    fs, path = pafs.FileSystem.from_uri(text)
    return FsPath(fs, path, text)


def probe_directory(path: Path) -> None:
    """Raise ``OSError`` unless a directory can be made at the local ``path`` (or written into it).

    Creates and removes a hidden directory in ``path``, or in its nearest
    existing parent when ``path`` does not exist yet; leaves nothing behind.
    """
    base = path.absolute()
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, f"{base} is not a directory")
    os.rmdir(tempfile.mkdtemp(prefix=".jaxherd-probe-", dir=base))


def probe_file(path: Path) -> None:
    """Raise ``OSError`` unless a file can be written at the local ``path``.

    Its directory must exist (nothing is created); a hidden temporary file is
    made there and removed, so nothing is left behind.
    """
    path = Path(path).absolute()
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, f"{path} is a directory")
    parent = path.parent
    if not parent.is_dir():
        if parent.exists():
            raise NotADirectoryError(errno.ENOTDIR, f"{parent} is not a directory")
        raise FileNotFoundError(errno.ENOENT, f"no directory {parent}")
    fd, tmp = tempfile.mkstemp(prefix=".jaxherd-probe-", dir=parent)
    os.close(fd)
    os.unlink(tmp)


def temp_path(path):
    """The temporary name :func:`atomic_write` uses for ``path``."""
    return path.with_name(f".{path.name}.{os.getpid()}{TMP_SUFFIX}")


def atomic_write(path, write) -> None:
    """Call ``write(binary_file)`` on a temporary file, then rename it to ``path``."""
    path = location(path)
    tmp = temp_path(path)
    try:
        if isinstance(path, FsPath):
            with path.fs.open_output_stream(tmp.path) as f:
                write(faults.kill_mid_write(f, path.name))
            path.fs.move(tmp.path, path.path)
        else:
            with open(tmp, "wb") as f:
                write(faults.kill_mid_write(f, path.name))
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
    path = location(path)
    if isinstance(path, FsPath):
        with path.fs.open_input_stream(path.path) as f:
            return json.loads(f.read())
    with open(path) as f:
        return json.load(f)


def write_parquet(path, df: pd.DataFrame) -> None:
    """Atomically write ``df`` (its index dropped) as one parquet file."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    atomic_write(path, lambda f: pq.write_table(table, f))


def read_parquet(path, columns=None) -> pd.DataFrame:
    """A parquet file or a directory of them (hidden files skipped) as one table."""
    path = location(path)
    if isinstance(path, FsPath):
        return pd.read_parquet(path.path, columns=columns, filesystem=path.fs)
    return pd.read_parquet(path, columns=columns)


def remove_tree(directory) -> None:
    """Delete ``directory`` and everything under it; nothing happens if it is missing."""
    directory = location(directory)
    if isinstance(directory, FsPath):
        if directory.exists():
            directory.fs.delete_dir(directory.path)
    else:
        shutil.rmtree(directory, ignore_errors=True)


def remove_temporaries(directory) -> int:
    """Delete the temporary files a killed writer left in ``directory``; returns how many."""
    stale = list(location(directory).glob(f".*{TMP_SUFFIX}"))
    for p in stale:
        p.unlink(missing_ok=True)
    return len(stale)
