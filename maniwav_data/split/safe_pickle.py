"""Load untrusted pickles (UMI's ``dataset_plan.pkl``) without running their code.

A pickle is a program: ``GLOBAL``/``STACK_GLOBAL`` opcodes import any callable and
``REDUCE`` calls it, so ``pickle.load`` on a file from elsewhere can run anything. This
unpickler admits only the globals that plain containers and numpy arrays need and refuses
everything else before it is imported, naming what the file asked for.

Plain containers can still be hostile: shared references make a 500-byte pickle a
"billion laughs" tree (a list of ten references to a list of ten references to ...) that
whatever walks it afterwards expands, and ``range``/``bytearray`` calls allocate what they
are asked for. So the file's size, every length a call asks for, and the items and depth
of the loaded tree (counting a shared object each time it is reached) are bounded.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from maniwav_data.errors import InputError, UnsafePickleError
from maniwav_data.store.remote import is_url, read_bytes

# (module, name) pairs a plan may reference. numpy moved its internals from numpy.core to
# numpy._core in 2.0; pickles written by either carry the name of their own version.
_NUMPY = {
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"),
    ("numpy._core.numeric", "_frombuffer"),
}
_PLAIN = {
    # protocol 0-2 pickles name the builtins module as Python 2 did
    (module, name)
    for module in ("builtins", "__builtin__")
    for name in (
        "list",
        "dict",
        "tuple",
        "set",
        "frozenset",
        "bytearray",
        "complex",
        "slice",
        "range",
        "int",
        "float",
        "str",
        "bytes",
        "bool",
    )
} | {
    ("collections", "OrderedDict"),
    # protocol 2 pickles of bytes (numpy arrays from Python 2 era tools) go through this
    ("_codecs", "encode"),
    ("codecs", "encode"),
    # UMI code sometimes keeps pathlib paths in plans; constructing one runs no code
    ("pathlib", "PosixPath"),
    ("pathlib", "WindowsPath"),
    ("pathlib", "PurePosixPath"),
    ("pathlib", "PureWindowsPath"),
    ("pathlib", "Path"),
}
ALLOWED_GLOBALS = frozenset(_NUMPY | _PLAIN)

# UMI's plans and tag detections are a few MB; these limits are far above any real one.
MAX_PICKLE_BYTES = 1 << 30
MAX_ITEMS = 50_000_000  # values reached walking the loaded tree (array elements included)
MAX_NODES = 2_000_000  # Python objects visited (each costs a loop step)
MAX_DEPTH = 64  # containers inside containers


def _bounded(make: Any, limit: int, what: str, path: Path | str) -> Any:
    """``make`` refusing an int or range argument longer than ``limit``."""

    def call(*args: Any) -> Any:
        for arg in args:
            n = len(arg) if isinstance(arg, range) else arg if isinstance(arg, int) else 0
            if n > limit:
                raise UnsafePickleError(f"pickle asks for a {what} of {n} items", path)
        return make(*args)

    return call


def check_tree(value: Any, path: Path | str, max_items: int = MAX_ITEMS) -> None:
    """Refuse a loaded pickle whose tree (shared objects counted where reached) has more
    than ``max_items`` values or ``MAX_NODES`` objects, or is nested deeper than
    ``MAX_DEPTH``.

    Raises:
        InputError: naming the limit exceeded.
    """
    stack: list[tuple[Any, int]] = [(value, 0)]
    seen = nodes = 0
    while stack:
        item, depth = stack.pop()
        nodes += 1
        if depth > MAX_DEPTH:
            raise InputError(f"pickle is nested deeper than {MAX_DEPTH} levels", path)
        if isinstance(item, np.ndarray):
            seen += item.size
            children: Any = item.flat if item.dtype == object else ()
        elif isinstance(item, dict):
            seen += len(item)
            children = [*item.keys(), *item.values()]
        elif isinstance(item, list | tuple | set | frozenset):
            seen += len(item)
            children = item
        else:
            seen += 1
            children = ()
        if seen > max_items or nodes > MAX_NODES:
            raise InputError(
                f"pickle expands to more than {max_items} values or {MAX_NODES} objects "
                "(shared references nested "
                "to blow up, a 'billion laughs' pickle?)",
                path,
            )
        stack.extend((child, depth + 1) for child in children)


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, file: io.BufferedIOBase, path: Path | str) -> None:
        super().__init__(file)
        self._path = path

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in ALLOWED_GLOBALS:
            raise UnsafePickleError(
                f"refused to load {module}.{name}: a plan may hold only plain containers "
                "and numpy arrays (this pickle would import and run other code)",
                self._path,
            )
        found = super().find_class(module, name)
        if name in ("range", "bytearray", "bytes"):  # bytearray(10**12) allocates 1 TB
            return _bounded(
                found, MAX_ITEMS if name == "range" else MAX_PICKLE_BYTES, name, self._path
            )
        return found

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafePickleError("refused a persistent reference in the pickle", self._path)


def load_pickle(path: str | Path) -> Any:
    """Unpickle ``path`` (a local file, or an fsspec URL read through fsspec) admitting only
    plain containers and numpy arrays.

    Raises:
        UnsafePickleError: when the pickle references anything else or asks for more than
            the limits allow.
        InputError: when the file is missing, truncated, not a pickle, or its tree is over
            the limits (:func:`check_tree`).
    """
    path = path if is_url(path) else Path(path)
    try:
        if isinstance(path, Path):
            size = path.stat().st_size
            if size > MAX_PICKLE_BYTES:
                raise InputError(f"pickle of {size} bytes is over {MAX_PICKLE_BYTES}", path)
            with path.open("rb") as fh:
                value = _RestrictedUnpickler(fh, path).load()  # type: ignore[arg-type]
        else:
            value = _RestrictedUnpickler(io.BytesIO(read_bytes(path)), path).load()
        check_tree(value, path)
        return value
    except InputError:
        raise
    except (MemoryError, RecursionError) as err:
        raise InputError(f"pickle too large or deep to load ({type(err).__name__})", path) from err
    except FileNotFoundError as err:
        raise InputError("no such file", path) from err
    except OSError as err:
        raise InputError(f"cannot read pickle ({err.strerror or err})", path) from err
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError) as err:
        raise InputError(f"not a readable pickle ({type(err).__name__}: {err})", path) from err
