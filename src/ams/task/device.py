"""Moving the task's tensors to the device the simulator's state lives on.

The task is built on the host (clips, robot constants and configs come from files and
numpy); with MuJoCo Warp on a GPU every tensor a step reads must sit beside Warp's arrays,
so the env moves its spec, motion bank, episode and adaptive state once after building
them, and each step's maths creates its tensors on the device of its inputs.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch


def to_device(value: Any, device: torch.device) -> Any:
    """``value`` with every tensor in it (dicts, lists, tuples, dataclass fields) on
    ``device``; other values as they are. What changes is copied; what holds no tensor is
    returned itself."""
    if isinstance(value, torch.Tensor):
        return value.to(device)
    if isinstance(value, dict):
        moved = {k: to_device(v, device) for k, v in value.items()}
        return value if all(moved[k] is value[k] for k in value) else moved
    if isinstance(value, (list, tuple)) and not hasattr(value, "_fields"):
        items = [to_device(v, device) for v in value]
        same = all(a is b for a, b in zip(items, value, strict=True))
        return value if same else type(value)(items)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        changes = {}
        for f in dataclasses.fields(value):
            old = getattr(value, f.name)
            new = to_device(old, device)
            if new is not old and f.init:
                changes[f.name] = new
        return dataclasses.replace(value, **changes) if changes else value
    return value
