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

Every call the pickle makes (``REDUCE``, ``NEWOBJ``, ``INST``/``OBJ``) and every array state
it sets (``BUILD``) is costed in bytes *before* it runs, and the sum over the whole file is
bounded (:func:`alloc_budget`): a real pickle's arrays are bytes held in the file, so what it
allocates is proportional to its size, while twenty 1 GiB ``bytearray`` calls or one
``ndarray((3e8,), object)`` in a 98-byte file are not. An object array's state must hold
exactly as many elements as its shape says (numpy crashes the process on a short list).
This needs the pure-Python unpickler (``pickle._Unpickler``), whose opcodes can be
overridden; plans are a few MB, so its speed does not matter.
"""

from __future__ import annotations

import io
import math
import pickle
import struct
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from maniwav_data.errors import InputError, UnsafePickleError
from maniwav_data.store.location import Location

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
MIN_ALLOC_BUDGET_BYTES = 256 << 20  # what any pickle may allocate through calls, in total
ALLOC_PER_FILE_BYTE = 4  # ... plus this much per byte of the file


def alloc_budget(file_bytes: int) -> int:
    """Bytes the calls and array states of a pickle of ``file_bytes`` may allocate in total."""
    return MIN_ALLOC_BUDGET_BYTES + ALLOC_PER_FILE_BYTE * file_bytes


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


_RECONSTRUCT = {
    (module, name)
    for module in ("numpy.core.multiarray", "numpy._core.multiarray")
    for name in ("_reconstruct",)
}


def _array_bytes(shape: Any, dtype: Any, path: Path | str) -> int:
    """Bytes of an array of ``shape`` and ``dtype`` (refusing a shape that is no shape)."""
    dims = (shape,) if isinstance(shape, int) else shape
    if not isinstance(dims, tuple | list) or not all(
        isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in dims
    ):
        raise UnsafePickleError(f"pickle asks for an array of shape {shape!r}", path)
    try:
        itemsize = np.dtype(dtype).itemsize
    except Exception:  # numpy refuses it itself when called; cost it as one byte
        itemsize = 1
    return math.prod(dims) * max(itemsize, 1)


_SIZED = str | bytes | bytearray | list | tuple | dict | set | frozenset | range


def _len(value: Any) -> int:
    """``len(value)`` of a built-in sized value, else 0."""
    try:
        return len(value) if isinstance(value, _SIZED) else 0
    except OverflowError:  # a range longer than sys.maxsize
        return 1 << 62


_PyUnpickler: Any = pickle._Unpickler  # type: ignore[attr-defined]


class _RestrictedUnpickler(_PyUnpickler):  # type: ignore[misc]
    """The pure-Python unpickler with imports restricted and allocations costed."""

    dispatch: ClassVar[dict[int, Any]] = dict(_PyUnpickler.dispatch)

    def __init__(self, file: io.BufferedIOBase, path: Path | str, budget_bytes: int) -> None:
        super().__init__(file)
        self._path = path
        self._budget = budget_bytes
        self._spent = 0
        self._kinds: dict[int, str] = {}  # id of an admitted global -> its name

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in ALLOWED_GLOBALS:
            raise UnsafePickleError(
                f"refused to load {module}.{name}: a plan may hold only plain containers "
                "and numpy arrays (this pickle would import and run other code)",
                self._path,
            )
        found = super().find_class(module, name)
        self._kinds[id(found)] = "_reconstruct" if (module, name) in _RECONSTRUCT else name
        return found

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafePickleError("refused a persistent reference in the pickle", self._path)

    def _spend(self, n_bytes: int, what: str) -> None:
        self._spent += n_bytes
        if self._spent > self._budget:
            raise UnsafePickleError(
                f"pickle's calls ask for {self._spent} bytes in all ({what} asks for {n_bytes}), "
                f"over the {self._budget} a pickle of its size may allocate",
                self._path,
            )

    def _cost(self, func: Any, args: tuple[Any, ...], kwargs: dict[str, Any]) -> int:
        """Bytes calling ``func(*args, **kwargs)`` may allocate, worked out without calling it."""
        kind = self._kinds.get(id(func), getattr(func, "__name__", "?"))
        if kind in ("ndarray", "_reconstruct"):
            rest = args[1:] if kind == "_reconstruct" else args
            shape = rest[0] if rest else kwargs.get("shape", ())
            dtype = rest[1] if len(rest) > 1 else kwargs.get("dtype", float)
            return _array_bytes(shape, dtype, self._path)
        if kind == "range":
            n = _len(range(*args)) if all(isinstance(a, int) for a in args) else 0
            if n > MAX_ITEMS:
                raise UnsafePickleError(f"pickle asks for a range of {n} items", self._path)
            return 64
        cost = 64
        for arg in (*args, *kwargs.values()):
            if isinstance(arg, range):  # materialised: an int object per item
                cost += 40 * _len(arg)
            elif kind in ("bytearray", "bytes") and type(arg) is int:
                # bytearray(10**12) allocates 1 TB
                if arg > MAX_PICKLE_BYTES:
                    raise UnsafePickleError(f"pickle asks for a {kind} of {arg} items", self._path)
                cost += arg
            elif isinstance(arg, bytes | bytearray):  # a copy at most
                cost += len(arg)
            else:  # a str or container copied or converted (str(b"..."): 4 characters a byte)
                cost += 8 * _len(arg)
        return cost

    def _call(
        self,
        func: Any,
        args: tuple[Any, ...],
        kwargs: dict[str, Any] | None = None,
        new: Any = None,
    ) -> Any:
        """``func(*args, **kwargs)``, or ``new.__new__(new, *args, **kwargs)`` (NEWOBJ), once
        its cost is within the budget."""
        kwargs = kwargs or {}
        named = new if new is not None else func
        kind = self._kinds.get(id(named), getattr(named, "__name__", "a call"))
        self._spend(self._cost(named, args, kwargs), kind)
        if new is not None:
            return new.__new__(new, *args, **kwargs)
        return func(*args, **kwargs)

    def _load_reduce(self) -> None:
        args = self.stack.pop()
        self.stack[-1] = self._call(self.stack[-1], tuple(args))

    def _load_newobj(self) -> None:
        args = self.stack.pop()
        cls = self.stack.pop()
        self.append(self._call(None, tuple(args), new=cls))

    def _load_newobj_ex(self) -> None:
        kwargs = self.stack.pop()
        args = self.stack.pop()
        cls = self.stack.pop()
        self.append(self._call(None, tuple(args), dict(kwargs), new=cls))

    def _instantiate(self, klass: Any, args: list[Any]) -> None:
        self.append(self._call(klass, tuple(args)))

    def _load_build(self) -> None:
        state, inst = self.stack[-1], self.stack[-2]
        if isinstance(inst, np.ndarray):
            self._check_array_state(state)
        _PyUnpickler.load_build(self)

    def _check_array_state(self, state: Any) -> None:
        """Refuse an ndarray state (``(version, shape, dtype, fortran, data)``) whose data
        does not fill its shape exactly, and cost the array it makes."""
        if not isinstance(state, tuple) or len(state) not in (4, 5):
            raise UnsafePickleError("pickle sets an array to a malformed state", self._path)
        shape, dtype, data = state[-4], state[-3], state[-1]
        if not isinstance(dtype, np.dtype):
            raise UnsafePickleError("pickle sets an array to a malformed state", self._path)
        n_bytes = _array_bytes(shape, dtype, self._path)
        self._spend(n_bytes, "an array state")
        n_items = n_bytes // max(dtype.itemsize, 1)
        if dtype.hasobject:
            if not isinstance(data, list) or len(data) != n_items:
                raise UnsafePickleError(
                    f"pickle sets an object array of {n_items} elements from "
                    f"{_len(data) if isinstance(data, list) else type(data).__name__} values",
                    self._path,
                )
        elif not isinstance(data, bytes | bytearray | str) or len(data) != n_bytes:
            raise UnsafePickleError(
                f"pickle sets an array of {n_bytes} bytes from "
                f"{_len(data) if isinstance(data, bytes | bytearray | str) else type(data).__name__}"
                " bytes of data",
                self._path,
            )

    dispatch[pickle.BUILD[0]] = _load_build
    dispatch[pickle.REDUCE[0]] = _load_reduce
    dispatch[pickle.NEWOBJ[0]] = _load_newobj
    dispatch[pickle.NEWOBJ_EX[0]] = _load_newobj_ex


def load_pickle(path: Location | str | Path) -> Any:
    """Unpickle ``path`` (a local file, or an fsspec URL read through fsspec) admitting only
    plain containers and numpy arrays.

    Raises:
        UnsafePickleError: when the pickle references anything else or asks for more than
            the limits allow.
        InputError: when the file is missing, truncated, not a pickle, or its tree is over
            the limits (:func:`check_tree`).
    """
    where = Location.of(path)
    local = None if where.remote else Path(str(path))  # as given, in messages
    path = where.url if local is None else local
    try:
        if local is not None:
            size = local.stat().st_size
            if size > MAX_PICKLE_BYTES:
                raise InputError(f"pickle of {size} bytes is over {MAX_PICKLE_BYTES}", path)
            with local.open("rb") as fh:
                value = _RestrictedUnpickler(fh, path, alloc_budget(size)).load()  # type: ignore[arg-type]
        else:
            data = where.read_bytes()
            value = _RestrictedUnpickler(io.BytesIO(data), path, alloc_budget(len(data))).load()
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
    except (
        pickle.UnpicklingError,
        EOFError,
        ValueError,
        TypeError,
        AttributeError,
        KeyError,  # the pure-Python unpickler's unknown opcode or memo key
        IndexError,  # ... its empty stack
        struct.error,  # ... its truncated length
    ) as err:
        raise InputError(f"not a readable pickle ({type(err).__name__}: {err})", path) from err
