"""Every command group over a table of broken inputs, as a careless or hostile user types
them: exit code 2, one `error:` line naming the problem, no traceback, nothing written or
changed in the output folder, and no code run by any input file."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from .conftest import run_ams, standing_clip

pytestmark = pytest.mark.slow  # ~25 CLI subprocesses


@pytest.fixture(scope="module")
def world(tmp_path_factory, g1_23):
    """Good and broken files side by side; ``out`` holds a library nothing may change."""
    root = tmp_path_factory.mktemp("bad")
    good = root / "good.npz"
    standing_clip(g1_23, frames=30).save(good)
    arrays = dict(np.load(good))
    np.savez(root / "empty_fps.npz", **{**arrays, "fps": np.array([])})
    np.savez(root / "text_fps.npz", **{**arrays, "fps": np.array("fast")})
    huge = {**arrays, "joint_pos": arrays["joint_pos"] * 0 + 1e6}
    np.savez(root / "huge_joints.npz", **huge)
    with open(root / "none_fps.pkl", "wb") as handle:
        pickle.dump({"root_pos": np.zeros((10, 3)), "root_rot": np.tile([0, 0, 0, 1.0], (10, 1)),
                     "dof_pos": np.zeros((10, 23)), "fps": None}, handle)
    (root / "binary.bin").write_bytes(bytes(range(256)) * 4)
    (root / "folder.npz").mkdir()
    (root / "a_file").write_text("not a folder")
    bvh = root / "short.bvh"
    bvh.write_text("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition "
                   "Zposition\n}\nMOTION\nFrames: 1\nFrame Time: 1e-300\n0 0 0\n")
    out = root / "out"
    assert run_ams("motion", "import", good, "--into", out).returncode == 0
    manifest_dir = root / "manifest_dir"
    (manifest_dir / "manifest.json").mkdir(parents=True)
    bad_metrics = root / "bad_eval"
    bad_metrics.mkdir()
    (bad_metrics / "metrics.json").write_text(json.dumps({"groups": "many"}))
    run = root / "bad_run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"kind": "teacher", "train": [1, 2]}))
    return root


CASES = {
    "import: fps empty": (["motion", "import", "{root}/empty_fps.npz", "--into", "{root}/out"],
                          "empty_fps.npz"),
    "import: fps text": (["motion", "import", "{root}/text_fps.npz", "--into", "{root}/out"],
                         "text_fps.npz"),
    "import: joints 1e6 rad": (["motion", "import", "{root}/huge_joints.npz", "--into",
                                "{root}/out"], "huge_joints.npz"),
    "import: GMR fps None": (["motion", "import", "{root}/none_fps.pkl", "--into",
                              "{root}/out"], "none_fps.pkl"),
    "import: a folder named .npz": (["motion", "import", "{root}/folder.npz", "--into",
                                     "{root}/out"], "folder.npz"),
    "import: --into a file": (["motion", "import", "{root}/good.npz", "--into",
                               "{root}/a_file"], "a_file"),
    "import: --fps 0": (["motion", "import", "{root}/good.npz", "--into", "{root}/out",
                         "--fps", "0"], "fps"),
    "import: --fps nan": (["motion", "import", "{root}/good.npz", "--into", "{root}/out",
                           "--fps", "nan"], "fps"),
    "import: --fps inf": (["motion", "import", "{root}/good.npz", "--into", "{root}/out",
                           "--fps", "inf"], "fps"),
    "ls: manifest is a folder": (["motion", "ls", "{root}/manifest_dir"], "manifest.json"),
    "synth: --out a file": (["synth", "--count", "1", "--out", "{root}/a_file"], "a_file"),
    "synth: --workers 0": (["synth", "--count", "1", "--out", "{root}/out", "--workers", "0"],
                           "workers"),
    "retarget: one frame, Frame Time 1e-300": (["retarget", "{root}/short.bvh", "--out",
                                                "{root}/out"], "short.bvh"),
    "retarget: --split nope": (["retarget", "{root}/short.bvh", "--out", "{root}/out",
                                "--split", "nope"], "split"),
    "train: --num-envs 0": (["train", "--motions", "{root}/out", "--out", "{root}/run",
                             "--num-envs", "0"], "num-envs"),
    "train: --max-iterations -1": (["train", "--motions", "{root}/out", "--out",
                                    "{root}/run", "--max-iterations", "-1"], "max-iterations"),
    "train: --symmetry sideways": (["train", "--motions", "{root}/out", "--out", "{root}/run",
                                    "--symmetry", "sideways"], "ppo.symmetry"),
    "train: --action-offset nope": (["train", "--motions", "{root}/out", "--out",
                                     "{root}/run", "--action-offset", "nope"],
                                    "command.action_offset"),
    "train: --set an unknown key": (["train", "--motions", "{root}/out", "--out", "{root}/run",
                                     "--set", "ppo.init_sd=0.3"], "ppo.init_sd"),
    "train: --set a word for a number": (["train", "--motions", "{root}/out", "--out",
                                          "{root}/run", "--set", "ppo.init_std=low"],
                                         "ppo.init_std"),
    "play: a file that is not an ONNX policy": (["play", "{root}/binary.bin", "--motion",
                                                  "{root}/out"], "binary.bin"),
    "export: a run that is not one": (["export", "{root}/bad_run", "--out", "{root}/p.onnx"],
                                      "bad_run"),
    "mirror: a library that is not one": (["motion", "mirror", "{root}/a_file"], "a_file"),
    "train: config of the wrong shape": (["train", "--resume", "{root}/bad_run"],
                                         "config.json"),
    "eval: a run that is not one": (["eval", "--policy", "{root}/bad_run", "--motions",
                                     "{root}/out", "--out", "{root}/ev"], "bad_run"),
    "table: a binary file": (["table", "{root}/binary.bin"], "binary.bin"),
    "table: metrics of the wrong shape": (["table", "{root}/bad_eval"], "metrics.json"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_is_one_clear_line(world, case):
    args, names = CASES[case]
    out = world / "out"
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    result = run_ams(*(a.format(root=world) for a in args))
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2, (case, result.returncode, result.stderr[-800:])
    assert "Traceback" not in result.stderr, (case, result.stderr[-800:])
    assert len(lines) == 1 and lines[0].startswith("error: "), (case, result.stderr)
    assert names in lines[0], (case, lines[0])
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    assert not (world / "run").exists() and not (world / "ev").exists()
