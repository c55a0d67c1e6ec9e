"""A pickle loader that refuses to run code: only numpy arrays and plain containers.

Motion pickles from other projects (the AMS generator, GMR) are plain dicts of arrays, yet a
pickle can name any importable callable, and protocol 4 resolves dotted names attribute by
attribute (``module.obj.__class__.__globals__`` reaches anything). So a global is admitted
only as an exact (module, name) pair from a fixed table, never by module, and a name with a
dot in it is refused before anything is imported or looked up.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

from ams.errors import ClipError

# What numpy arrays, numpy scalars and plain containers need to be rebuilt; nothing else.
_ALLOWED: frozenset[tuple[str, str]] = frozenset({
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
    ("collections", "OrderedDict"),
    ("builtins", "set"), ("builtins", "frozenset"), ("builtins", "complex"),
    ("_codecs", "encode"),  # protocol 2 stores array bytes as latin-1 text
    # numpy ≥ 1.25 pickles some dtypes by their class in numpy.dtypes; the concrete classes:
    *(("numpy.dtypes", f"{kind}DType") for kind in (
        "Bool", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64",
        "Byte", "UByte", "Short", "UShort", "Int", "UInt", "Long", "ULong", "LongLong",
        "ULongLong", "Float16", "Float32", "Float64", "LongDouble", "Complex64", "Complex128",
        "CLongDouble", "Str", "Bytes", "Void", "Object", "DateTime64", "TimeDelta64")),
})


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if "." in name or (module, name) not in _ALLOWED:
            raise pickle.UnpicklingError(f"refused global {module}.{name}")
        return super().find_class(module, name)


def load_pickle(path: str | Path) -> Any:
    """Load a data-only pickle; a file that needs any other global raises ClipError."""
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            return _RestrictedUnpickler(handle).load()
    except FileNotFoundError:
        raise ClipError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ClipError(f"{path}: is a folder, not a pickle") from None
    except pickle.UnpicklingError as exc:
        if "refused global" in str(exc):
            raise ClipError(
                f"{path}: pickle refused, it needs {str(exc).removeprefix('refused global ')}"
                " (only numpy arrays and plain containers are loaded; joblib files are not)"
            ) from None
        raise ClipError(f"{path}: not a readable pickle ({exc})") from None
    except Exception as exc:
        raise ClipError(f"{path}: not a readable pickle ({type(exc).__name__}: {exc})") from None
