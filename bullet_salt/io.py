"""Files in and out: bundled scenes, output folders, atomic writes, event tables, JSON, plots.

Every tool that writes files (the command line, figures, sweeps, the report, the studies)
writes through this module, so that every output is written to a temporary name and renamed
(no partial file is ever left), an unwritable output is one :class:`InputError`, JSON is
written one way (strict JSON: NaN and infinities become ``null``) and matplotlib's non-GUI
backend is chosen in one place.

Bundled files (``bullet_salt/models``, shipped with the package; ``models/`` at the top of the
repository points there): the paper scene, the hard cases, example sweeps, an example camera CSV.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pandas as pd

from .errors import InputError

__all__ = ["MODELS", "PAPER_SCENE", "default_scene", "atomic_write", "check_writable",
           "prepare_out_dir", "json_clean", "dumps", "write_json", "null_to_nan", "TABLE_META_KEY",
           "encode_table", "encode_columns", "write_table", "read_table", "table_meta", "pyplot"]

#: The folder of bundled scene, hard-case and sweep files (package data).
MODELS = Path(__file__).resolve().parent / "models"
#: The paper scene (particles A, B, C): the default ``--scene`` of every command.
PAPER_SCENE = MODELS / "paper.toml"


def default_scene() -> Path:
    """The default scene file: ``models/paper.toml`` of the working folder if there is one
    (a checkout of the repository), else the bundled paper scene."""
    local = Path("models/paper.toml")
    return local if local.is_file() else PAPER_SCENE


# --- output folders and atomic writes ----------------------------------------------------------

def atomic_write(path: str | Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a temporary file next to ``path``, then rename it into place.

    Raises :class:`InputError` if the folder cannot be written; nothing is left behind on
    failure. The temporary name ends in ``path``'s suffix (matplotlib reads the format there).
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"output folder {folder} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=folder)
    except OSError as exc:
        raise InputError(f"cannot write to {folder}: {exc.strerror or exc}") from None
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file ordinary permissions
        os.replace(tmp, path)
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror or exc}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def check_writable(folder: str | Path) -> Path:
    """Raise :class:`InputError` unless a file can be created in the existing ``folder`` (a
    probe file, removed at once): commands call it before a run, so an unwritable output is
    refused in one line before any work, not after it."""
    folder = Path(folder) if str(folder) else Path(".")
    if not folder.is_dir():
        raise InputError(f"output folder {folder} does not exist")
    try:
        tempfile.NamedTemporaryFile(dir=folder, prefix=".probe", delete=True).close()
    except OSError as exc:
        raise InputError(f"cannot write to output folder {folder}: {exc.strerror or exc}") from None
    return folder


def prepare_out_dir(path: str | Path) -> Path:
    """Create an output folder (and parents) or raise :class:`InputError` saying why not."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot write to output folder {path}: {exc.strerror or exc}") from None
    return check_writable(path)


# --- JSON ----------------------------------------------------------------------------------

def json_clean(obj: Any) -> Any:
    """JSON-safe copy: numpy scalars/arrays to Python, tuples to lists, NaN/inf to None, keys to
    str, anything else unknown (paths, dataclasses' reprs) to its ``str``."""
    t = type(obj)                  # exact built-in types first: the ABC checks below are slow
    if t is float:
        return obj if math.isfinite(obj) else None
    if t is str or t is int or t is bool or obj is None:
        return obj
    if t is dict:
        return {str(k): json_clean(v) for k, v in obj.items()}
    if t is list or t is tuple:
        return [json_clean(v) for v in obj]
    if isinstance(obj, Mapping):
        return {str(k): json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [json_clean(v) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)


def dumps(obj: Any, indent: int | None = None) -> str:
    """``obj`` as strict JSON (:func:`json_clean` first: NaN and infinities become null)."""
    return json.dumps(json_clean(obj), indent=indent, allow_nan=False, ensure_ascii=False)


def write_json(path: str | Path, obj: Any, indent: int | None = 1) -> None:
    """Write ``obj`` as strict JSON (:func:`dumps`), atomically."""
    text = dumps(obj, indent)
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def null_to_nan(values: Mapping[str, Any]) -> dict[str, Any]:
    """A flat record read back from JSON with its nulls as NaN (numbers that were NaN)."""
    return {k: math.nan if v is None else v for k, v in values.items()}


# --- event tables ------------------------------------------------------------------------------

#: Parquet metadata key holding a table's attrs (JSON)
TABLE_META_KEY = b"bullet_salt"


def encode_table(df, attrs: Mapping[str, Any] | None = None) -> bytes:
    """An event table as Parquet bytes; ``attrs`` (default ``df.attrs``) go in as JSON under the
    ``bullet_salt`` metadata key (restored by :func:`read_table`).

    Built from the column arrays (no pandas index/dtype metadata: the columns are plain int64,
    float64, bool and str), uncompressed, dictionary encoding only for the string column and
    no column statistics: about 3x faster than ``DataFrame.to_parquet`` defaults for a
    2000-event table (≈1 vs 2.8 ms), for a file about 10 % smaller. Sweeps encode one table
    per task.
    """
    attrs = df.attrs if attrs is None else attrs
    if df.attrs:
        df = df.copy(deep=False)
        df.attrs = {}  # pandas would deep-copy attrs on every column access
    return encode_columns({c: s.to_numpy() for c, s in df.items()}, attrs)


def encode_columns(columns: Mapping[str, Any], attrs: Mapping[str, Any]) -> bytes:
    """:func:`encode_table` from plain column arrays ({name: 1-D numpy array}), no DataFrame:
    the one-row statistics table of a streamed sweep task has some 130 columns, and going
    through pandas cost 10-20 ms of its ~100 ms."""
    strings = [c for c, v in columns.items() if getattr(v, "dtype", None) == object]
    table = pa.table(dict(columns), metadata={TABLE_META_KEY: dumps(attrs).encode()})
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="none", use_dictionary=strings, write_statistics=False)
    return sink.getvalue().to_pybytes()


def write_table(df, path: str | Path) -> None:
    """Write an event table atomically: Parquet (attrs kept as JSON metadata) or CSV by suffix."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise InputError(f"--out must end in .parquet or .csv, got {path.name!r}")

    def write(tmp: Path) -> None:
        if suffix == ".csv":
            df.to_csv(tmp, index=False)
        else:
            tmp.write_bytes(encode_table(df))

    atomic_write(path, write)


def read_table(path: str | Path):
    """Read an event table written by :func:`write_table` (attrs restored for Parquet)."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        df = pd.read_csv(path)
    else:
        table = pq.read_table(path)
        df = table.to_pandas()
        meta = table.schema.metadata or {}
        if TABLE_META_KEY in meta:
            df.attrs = json.loads(meta[TABLE_META_KEY])
    if "kind" in df.columns:
        df["kind"] = df["kind"].astype(object)
    return df


def table_meta(path: str | Path) -> dict[str, Any]:
    """The attrs stored in a Parquet table's metadata (read without the data)."""
    return json.loads(pq.read_schema(path).metadata[TABLE_META_KEY])


# --- plots -------------------------------------------------------------------------------------

def pyplot():
    """``matplotlib.pyplot`` on the non-GUI Agg backend (chosen here, once, for every tool:
    headless machines and worker processes). Paper figures use ``Figure`` objects instead."""
    # lazy: matplotlib is slow to import (docs/architecture.md, Imports); only plots need it
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after use("Agg"): the backend is chosen before pyplot loads
    return plt
