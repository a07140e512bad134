"""Atomic artifact writing: a file is either absent or complete, never half-written."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary file in the same folder (``.<name>.*.tmp``,
    flushed to disk) and ``os.replace``, then sync the folder: a crash leaves the old file or
    the new one, never a part of either (at most a temporary file, which the pipeline removes
    when it next opens the folder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        _sync_dir(path.parent)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def _sync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # a platform without directory handles
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Atomically write UTF-8 text."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int | None = 2) -> Path:
    """Atomically write ``obj`` as strict JSON: numpy scalars and arrays converted, and every
    non-finite float (NaN, infinity: a figure that is undefined) written as ``null``."""
    text = json.dumps(strict(obj), indent=indent, default=_json_default, allow_nan=False)
    return atomic_write_text(path, text + "\n")


def strict(obj: Any) -> Any:
    """``obj`` with numpy values as Python ones and non-finite floats as ``None``, so that it
    serialises as strict JSON (RFC 8259 has no NaN or Infinity)."""
    import math

    import numpy as np

    if isinstance(obj, dict):
        return {k: strict(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    if hasattr(o, "__array__"):
        return np.asarray(o).tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def read_json(path: str | os.PathLike) -> Any:
    """Read a JSON file; ``ValueError`` naming the file on a missing file or bad JSON."""
    try:
        with open(path) as fh:
            return json.load(fh)
    except OSError as e:
        raise ValueError(f"cannot read {str(path)!r}: {e.strerror or e}") from e
    except json.JSONDecodeError as e:
        raise ValueError(f"{str(path)!r} is not valid JSON: {e}") from e


def save_checkpoint(path: str | os.PathLike, tree: Any) -> Path:
    """Write the pytree ``tree`` (e.g. a trainer's ``RunnerState``) as flax msgpack,
    atomically; returns the path."""
    import jax
    from flax import serialization

    return atomic_write_bytes(path, serialization.to_bytes(jax.device_get(tree)))


def load_checkpoint(path: str | os.PathLike, template: Any) -> Any:
    """Read a checkpoint written by :func:`save_checkpoint` into the structure of ``template``
    (e.g. ``trainer.init(any_key)``), as jax arrays.

    Raises:
      ValueError: an unreadable file or a checkpoint that does not match the template.
    """
    import jax
    import jax.numpy as jnp
    from flax import serialization

    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as e:
        raise ValueError(f"cannot read checkpoint {str(path)!r}: {e}") from e
    try:
        restored = serialization.from_bytes(template, data)
    except Exception as e:  # noqa: BLE001 - msgpack/structure errors vary
        raise ValueError(f"checkpoint {str(path)!r} does not match this run: {e}") from e
    return jax.tree.map(jnp.asarray, restored)
