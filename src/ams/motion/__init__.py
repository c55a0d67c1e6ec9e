"""Motion clips: the format, importers, validation and the library.

The package's names load on first use, so that a leaf module (``ams.motion.quat``) can be
imported by ``ams.robot.floor``, which ``ams.motion.clip`` itself needs, without a cycle.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ams.motion.clip import Clip, clip_from_joints, load_clip

__all__ = ["Clip", "clip_from_joints", "load_clip"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from ams.motion import clip

        return getattr(clip, name)
    raise AttributeError(f"module 'ams.motion' has no attribute {name!r}")
