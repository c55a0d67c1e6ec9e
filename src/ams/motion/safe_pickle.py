"""A pickle loader that refuses to run code: only numpy arrays and plain containers.

Motion pickles from other projects (the AMS generator, GMR) are plain dicts of arrays, yet a
pickle can name any importable callable. We admit the handful of numpy reconstructors an
array needs and refuse everything else, naming the refused global in the error.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

from ams.errors import ClipError

_ALLOWED = {
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
    ("collections", "OrderedDict"),
    ("builtins", "set"), ("builtins", "frozenset"), ("builtins", "complex"),
}
_DTYPE_MODULES = ("numpy.dtypes",)


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _ALLOWED or module in _DTYPE_MODULES:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refused global {module}.{name}")


def load_pickle(path: str | Path) -> Any:
    """Load a data-only pickle; a file that needs any other global raises ClipError."""
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            return _RestrictedUnpickler(handle).load()
    except FileNotFoundError:
        raise ClipError(f"{path}: no such file") from None
    except pickle.UnpicklingError as exc:
        if "refused global" in str(exc):
            raise ClipError(
                f"{path}: pickle refused, it needs {str(exc).removeprefix('refused global ')}"
                " (only numpy arrays and plain containers are loaded; joblib files are not)"
            ) from None
        raise ClipError(f"{path}: not a readable pickle ({exc})") from None
    except Exception as exc:
        raise ClipError(f"{path}: not a readable pickle ({type(exc).__name__}: {exc})") from None
