"""The main job end to end at the smallest size: every stage runs on real data."""

import json

import pytest

from ams.demo import run_demo
from ams.motion.library import Library

pytestmark = pytest.mark.slow  # the whole pipeline end to end


def test_demo_runs_the_whole_pipeline(tmp_path):
    report = run_demo(tmp_path, train_minutes=0.05, num_envs=8, synth_train=2, synth_test=1,
                      workers=1, log=lambda line: None)
    text = report.read_text()
    assert "| AMS (ours) |" in text and "Held-out clips" in text
    library = Library.open(tmp_path / "library")
    splits = {(e.source, e.split) for e in library.entries.values()}
    assert {("synthetic", "train"), ("synthetic", "test"), ("mocap", "train"),
            ("mocap", "test")} <= splits
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["iterations"] >= 1
    for split in ("train", "test"):
        groups = summary["eval"][split]
        assert {"mocap", "synthetic", "all"} <= set(groups)
        assert 0.0 <= groups["all"]["success_pct"] <= 100.0
    for png in ("runs/teacher/training_curves.png", "eval_train/per_motion_errors.png",
                "library/contact_sheet.png"):
        assert (tmp_path / png).stat().st_size > 1000
    # Every clip has its row in the report, and the verdict names exactly the clips whose
    # evaluation succeeded.
    per_clip = text.split("## Per clip")[1]
    for name in library.entries:
        assert f"| {name} |" in per_clip
    succeeded = [line.split(" | ")[0].strip("| ") for line in per_clip.splitlines()
                 if line.startswith("| ") and " | yes | " in line]
    assert summary["tracked_end_to_end"] == succeeded
    assert ("No clip is tracked end to end" in per_clip) == (not succeeded)
