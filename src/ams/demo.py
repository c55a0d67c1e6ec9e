"""The main job at laptop scale: what exists of the pipeline, end to end."""

from __future__ import annotations

import warnings
from pathlib import Path

from ams.assets import sample_clips
from ams.errors import AmsError
from ams.motion.importers import import_file
from ams.motion.library import Library
from ams.motion.validate import check_clip
from ams.robot import load_robot


def run_demo(out: Path, robot_name: str = "g1_23dof") -> dict:
    """Import the registry's real G1 clips into ``out/library`` and validate them."""
    robot = load_robot(robot_name)
    library = Library(out / "library")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for path in sample_clips():
            for clip in import_file(path, robot, source="mocap"):
                library.add(clip, "train")
    library.save()
    problems = {name: check_clip(library.load(name)) for name in library.entries}
    bad = {name: p for name, p in problems.items() if p}
    if bad:
        raise AmsError(f"demo library has invalid clips: {bad}")
    return {"robot": robot.info(), "library": library, "warnings": [str(w.message) for w in caught]}
