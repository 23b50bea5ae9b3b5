"""Load untrusted pickles (UMI's ``dataset_plan.pkl``) without running their code.

A pickle is a program: ``GLOBAL``/``STACK_GLOBAL`` opcodes import any callable and
``REDUCE`` calls it, so ``pickle.load`` on a file from elsewhere can run anything. This
unpickler admits only the globals that plain containers and numpy arrays need and refuses
everything else before it is imported, naming what the file asked for.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any

from ..errors import InputError, UnsafePickleError
from ..remote import is_url, read_bytes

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
        return super().find_class(module, name)

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafePickleError("refused a persistent reference in the pickle", self._path)


def load_pickle(path: str | Path) -> Any:
    """Unpickle ``path`` (a local file, or an fsspec URL read through fsspec) admitting only
    plain containers and numpy arrays.

    Raises:
        UnsafePickleError: when the pickle references anything else.
        InputError: when the file is missing, truncated or not a pickle.
    """
    path = path if is_url(path) else Path(path)
    try:
        if isinstance(path, Path):
            with path.open("rb") as fh:
                return _RestrictedUnpickler(fh, path).load()  # type: ignore[arg-type]
        return _RestrictedUnpickler(io.BytesIO(read_bytes(path)), path).load()
    except UnsafePickleError:
        raise
    except FileNotFoundError as err:
        raise InputError("no such file", path) from err
    except OSError as err:
        raise InputError(f"cannot read pickle ({err.strerror or err})", path) from err
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError) as err:
        raise InputError(f"not a readable pickle ({type(err).__name__}: {err})", path) from err
