"""Saving and loading agents without pickle.

A saved agent is a zip archive with two members: ``meta.json`` (class name, constructor arguments,
spaces, counters; plain JSON) and ``arrays.npz`` (numpy arrays, read with ``allow_pickle=False``). So
loading never executes code from the file: an archive that carries pickled objects, or anything else
we did not write, is refused with :class:`UnsafeOrCorruptFileError`.
"""

from __future__ import annotations

import io
import json
import os
import pathlib
import zipfile
from typing import Any

import numpy as np
from gymnasium import spaces

FORMAT = "gps-agents/1"


class UnsafeOrCorruptFileError(ValueError):
    """The file is not a gps-agents save, is damaged, or contains data we refuse to load."""


def _as_path(path: str | pathlib.Path | io.IOBase, suffix: str = ".zip"):
    if isinstance(path, (str, pathlib.Path)):
        path = pathlib.Path(path)
        return path if path.suffix else path.with_suffix(suffix)
    return path


def space_to_json(space: spaces.Space) -> dict[str, Any]:
    """A JSON description of a Box space (the only kind the trajectory agents use)."""
    if not isinstance(space, spaces.Box):
        raise TypeError(f"Only Box spaces can be saved, got {space}.")
    return {"type": "Box", "low": space.low.tolist(), "high": space.high.tolist(), "dtype": str(space.dtype)}


def space_from_json(desc: dict[str, Any]) -> spaces.Box:
    if desc.get("type") != "Box":
        raise UnsafeOrCorruptFileError(f"Unknown space description {desc!r}.")
    dtype = np.dtype(desc["dtype"])
    return spaces.Box(np.asarray(desc["low"], dtype=dtype), np.asarray(desc["high"], dtype=dtype), dtype=dtype)


def save_archive(path, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> pathlib.Path | io.IOBase:
    """Write ``meta`` (JSON-serialisable) and ``arrays`` (numeric numpy arrays) to a zip archive."""
    for name, a in arrays.items():
        if np.asarray(a).dtype == object:
            raise TypeError(f"Array {name!r} has dtype object; only numeric arrays are saved.")
    target = _as_path(path)
    if isinstance(target, pathlib.Path):
        target.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    np.savez(buffer, **{k: np.asarray(v) for k, v in arrays.items()})
    with zipfile.ZipFile(target, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("meta.json", json.dumps({"format": FORMAT, **meta}, indent=1))
        archive.writestr("arrays.npz", buffer.getvalue())
    return target


def save_archive_atomic(path, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> pathlib.Path:
    """:func:`save_archive` to a temporary file, then rename it over ``path`` (never a half-written file)."""
    target = _as_path(path)
    if not isinstance(target, pathlib.Path):
        raise TypeError("Atomic saves need a file path.")
    tmp = target.with_name(f".{target.name}.tmp")
    save_archive(tmp, meta, arrays)
    os.replace(tmp, target)
    return target


def load_archive(path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read an archive written by :func:`save_archive`, refusing anything that needs unpickling.

    :raises FileNotFoundError: if the file does not exist.
    :raises UnsafeOrCorruptFileError: if it is not a gps-agents archive, is damaged, or holds object arrays.
    """
    source = _as_path(path)
    if isinstance(source, pathlib.Path) and not source.exists():
        raise FileNotFoundError(f"No saved agent at {source}.")
    try:
        with zipfile.ZipFile(source, "r") as archive:
            names = set(archive.namelist())
            if not {"meta.json", "arrays.npz"} <= names:
                raise UnsafeOrCorruptFileError(
                    f"{source} is not a gps-agents save (members: {sorted(names)}). Files written by "
                    "stable-baselines3's own save() contain pickled objects and are not loaded here."
                )
            meta = json.loads(archive.read("meta.json").decode("utf-8"))
            raw = archive.read("arrays.npz")
    except zipfile.BadZipFile as err:
        raise UnsafeOrCorruptFileError(f"{source} is not a readable zip archive ({err}); the file is damaged.") from err
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise UnsafeOrCorruptFileError(f"{source}: meta.json is damaged ({err}).") from err
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise UnsafeOrCorruptFileError(f"{source}: unknown format {meta.get('format') if isinstance(meta, dict) else meta!r}.")
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
    except ValueError as err:  # numpy refuses object arrays when allow_pickle=False
        raise UnsafeOrCorruptFileError(
            f"{source} contains pickled objects, which would run code when loaded; refused ({err})."
        ) from err
    except (OSError, zipfile.BadZipFile, EOFError) as err:
        raise UnsafeOrCorruptFileError(f"{source}: arrays.npz is damaged ({err}).") from err
    return meta, arrays
