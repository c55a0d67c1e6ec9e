"""Opt-in `torch.compile` for the hot path, with an eager fallback.

At laptop batch sizes the task maths is hundreds of tiny torch ops whose dispatch overhead,
not arithmetic, sets the speed; inductor fuses them into a few C++ loops. Compilation needs
a C++ compiler: where it fails the function runs eagerly, with one warning, rather than
stopping a long run.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable
from typing import TypeVar

import torch

F = TypeVar("F", bound=Callable)


def compiled(fn: F) -> F:
    """``fn`` compiled for fixed shapes, or ``fn`` itself once compilation has failed."""
    fast = torch.compile(fn, dynamic=False)
    failed = False

    @functools.wraps(fn)
    def run(*args, **kwargs):
        nonlocal failed
        if not failed:
            try:
                return fast(*args, **kwargs)
            except torch._dynamo.exc.BackendCompilerFailed as error:  # no compiler, bad flags
                failed = True
                warnings.warn(f"torch.compile failed, running eagerly: {error}", stacklevel=2)
        return fn(*args, **kwargs)

    return run  # type: ignore[return-value]
