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
    when it next opens the folder).

    Raises:
      OSError: the write failed (a full disk, a folder that refuses writes), with ``filename``
        the path: the old file, if any, is left as it was and the temporary file removed.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise _naming(e, path) from e
    try:
        _write_synced(fd, data)
        os.replace(tmp, path)
        _sync_dir(path.parent)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(e, OSError):
            raise _naming(e, path) from e
        raise
    return path


def _write_synced(fd: int, data: bytes) -> None:
    """Write all of ``data`` to the open file ``fd``, flush it to disk and close it."""
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _naming(e: OSError, path: Path) -> OSError:
    """``e`` as an ``OSError`` of the same errno whose ``filename`` is ``path``."""
    return OSError(e.errno, e.strerror or str(e), str(path))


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


#: the largest JSON file :func:`read_json` reads (bytes)
MAX_JSON_BYTES = 256 * 2**20


def parse_json(text: str | bytes, what: str = "JSON text") -> Any:
    """Parse strict JSON (no ``NaN`` / ``Infinity``, as :func:`atomic_write_json` writes).

    Raises:
      ValueError: naming ``what``: not UTF-8 (a binary file), not valid or not strict JSON,
        nested too deeply to parse.
    """
    def refuse(token: str) -> Any:
        raise ValueError(f"{what} holds {token}, which strict JSON does not allow (null is "
                         "the undefined figure)")

    try:
        if isinstance(text, bytes):
            text = text.decode("utf-8")
        return json.loads(text, parse_constant=refuse)
    except UnicodeDecodeError as e:
        raise ValueError(f"{what} is not UTF-8 text (a binary file?): {e}") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{what} is not valid JSON: {e}") from None
    except RecursionError:
        raise ValueError(f"{what} nests too deeply to read") from None


def read_json(path: str | os.PathLike, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """Read a strict JSON file (:func:`parse_json`) of at most ``max_bytes`` bytes.

    Raises:
      ValueError: naming the file: missing or unreadable, larger than ``max_bytes``, or not
        strict JSON.
    """
    try:
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as e:
        raise ValueError(f"cannot read {str(path)!r}: {e.strerror or e}") from e
    if len(data) > max_bytes:
        raise ValueError(f"{str(path)!r} is larger than {max_bytes} bytes, the most read")
    return parse_json(data, repr(str(path)))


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
      ValueError: an unreadable, truncated or corrupt file, or a checkpoint that does not
        match the template (structure, or a leaf's shape or dtype).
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
    check_leaves(Path(path), restored, template)
    return jax.tree.map(jnp.asarray, restored)


def check_leaves(path: str | os.PathLike, tree: Any, template: Any) -> None:
    """Raise ``ValueError`` naming the first leaf of ``tree`` whose shape or kind of dtype
    (float, int, bool...: a Python int in the template is int64, its saved value int32)
    differs from ``template``'s (a checkpoint of another network or env restores without
    complaint)."""
    import jax
    import numpy as np

    leaves = jax.tree_util.tree_leaves_with_path(template)
    for (where, want), got in zip(leaves, jax.tree.leaves(tree), strict=True):
        got, want = np.asarray(got), np.asarray(want)
        if got.shape != want.shape or got.dtype.kind != want.dtype.kind:
            raise ValueError(f"checkpoint {str(path)!r} does not match this run at "
                             f"{jax.tree_util.keystr(where)}: {got.dtype}{list(got.shape)}, "
                             f"expected {want.dtype}{list(want.shape)}")
