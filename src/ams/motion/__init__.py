"""Motion clips: the format, importers, validation and the library."""

from ams.motion.clip import Clip, clip_from_joints, load_clip

__all__ = ["Clip", "clip_from_joints", "load_clip"]
