"""The motion CLI as a user meets it: imports, listings, checks and every bad input."""

import json
import pickle

import numpy as np
import pytest

from ams.motion.library import Library
from ams.motion.validate import check_clip

from .conftest import run_ams, standing_clip


@pytest.fixture(scope="module")
def library(tmp_path_factory, flat_ground_paths):
    root = tmp_path_factory.mktemp("lib")
    result = run_ams("motion", "import", *flat_ground_paths, "--into", root, "--source", "mocap")
    assert result.returncode == 0, result.stderr
    return root


def test_import_writes_clips_and_manifest(library, flat_ground_paths):
    manifest = json.loads((library / "manifest.json").read_text())
    names = sorted(e["name"] for e in manifest["clips"])
    assert names == sorted(p.stem for p in flat_ground_paths)
    for entry in manifest["clips"]:
        assert set(entry) >= {"name", "source", "split", "frames", "fps", "sha256"}
        assert entry["fps"] == 50.0 and entry["split"] == "train" and entry["source"] == "mocap"
        assert (library / entry["file"]).exists()


def test_a_clip_below_the_floor_is_refused(holosoma_paths, tmp_path):
    slope = next(p for p in holosoma_paths if "slope" in p.stem)  # made on a slope terrain
    result = run_ams("motion", "import", slope, "--into", tmp_path / "lib")
    assert result.returncode == 2 and "below the floor" in result.stderr
    assert not (tmp_path / "lib" / "manifest.json").exists()


def test_import_is_idempotent(library, flat_ground_paths):
    before = {p.name: p.read_bytes() for p in library.iterdir()}
    result = run_ams("motion", "import", *flat_ground_paths, "--into", library, "--source", "mocap")
    assert result.returncode == 0 and "0 written" in result.stdout
    assert {p.name: p.read_bytes() for p in library.iterdir()} == before


def test_imported_clips_are_valid(library):
    lib = Library.open(library)
    for name in lib.entries:
        assert check_clip(lib.load(name)) == []
    result = run_ams("motion", "check", library)
    assert result.returncode == 0 and "2 clips checked, 0 invalid" in result.stdout


def test_ls_prints_counts_and_seconds(library):
    result = run_ams("motion", "ls", library)
    assert result.returncode == 0
    mocap = next(line for line in result.stdout.splitlines() if "mocap" in line)
    assert "train" in mocap and " 2 " in mocap
    total = sum(e.seconds for e in Library.open(library).entries.values())
    assert f"{total:.1f}" in result.stdout


@pytest.mark.slow
def test_check_reports_each_problem_and_fails(g1_23, tmp_path):
    good = standing_clip(g1_23, name="good")
    good.save(tmp_path / "good.npz")
    broken = standing_clip(g1_23, name="moved")
    broken.body_pos_w = broken.body_pos_w.copy()
    broken.body_pos_w[5, 3, 0] += 0.01  # a body 10 mm away from FK
    broken.save(tmp_path / "moved.npz")
    bent = standing_clip(g1_23, name="bent")
    bent.joint_pos = bent.joint_pos.copy()
    bent.joint_pos[:, g1_23.joint_names.index("left_knee_joint")] = 3.5  # past the limit
    bent.save(tmp_path / "bent.npz")
    assert run_ams("motion", "check", tmp_path / "good.npz").returncode == 0
    result = run_ams("motion", "check", tmp_path / "moved.npz")
    assert result.returncode == 1 and "disagree with FK by 10.0 mm" in result.stdout
    result = run_ams("motion", "check", tmp_path / "bent.npz")
    assert result.returncode == 1 and "joint limits exceeded" in result.stdout
    assert "left_knee_joint" in result.stdout


def test_check_flags_a_tampered_library_clip(g1_23, tmp_path):
    lib = Library(tmp_path)
    lib.add(standing_clip(g1_23, name="a"))
    lib.add(standing_clip(g1_23, name="b"))
    lib.save()
    (tmp_path / "b.npz").write_bytes(b"not a zip any more")
    result = run_ams("motion", "check", tmp_path)
    assert result.returncode == 1
    assert result.stdout.splitlines()[0] == "b: sha256 differs from the manifest"
    assert "2 clips checked, 1 invalid" in result.stdout


def _bad_inputs(tmp_path, real_npz):
    """Each broken file with the phrase its one-line error must contain."""
    cases = {}
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(real_npz.read_bytes()[:5000])
    cases[truncated] = "not a readable npz"
    with np.load(real_npz) as data:
        arrays = {k: data[k] for k in data.files}
    wrong = dict(arrays, joint_pos=arrays["joint_pos"][:, :20])
    np.savez(tmp_path / "wrong_shape.npz", **wrong)
    cases[tmp_path / "wrong_shape.npz"] = "joint_pos has 20 columns but 29 joint_names"
    nan = dict(arrays, joint_pos=arrays["joint_pos"].copy())
    nan["joint_pos"][10, 12] = np.nan
    np.savez(tmp_path / "nan.npz", **nan)
    cases[tmp_path / "nan.npz"] = "NaN"
    names = arrays["joint_names"].copy()
    names[3] = "left_tail_joint"
    np.savez(tmp_path / "unknown_joint.npz", **dict(arrays, joint_names=names))
    cases[tmp_path / "unknown_joint.npz"] = "joints unknown to g1_23dof: left_tail_joint"
    with open(tmp_path / "not_motion.pkl", "wb") as handle:
        pickle.dump({"weights": np.zeros(3)}, handle)
    cases[tmp_path / "not_motion.pkl"] = "not a motion pickle"
    with open(tmp_path / "evil.pkl", "wb") as handle:
        handle.write(b"cos\nsystem\n(S'echo pwned'\ntR.")
    cases[tmp_path / "evil.pkl"] = "pickle refused"
    (tmp_path / "motion.txt").write_text("hello")
    cases[tmp_path / "motion.txt"] = "unknown motion format"
    return cases


@pytest.mark.slow
def test_bad_input_is_one_line_and_leaves_the_library_untouched(library, flat_ground_paths,
                                                                 tmp_path):
    before = {p.name: p.read_bytes() for p in library.iterdir()}
    for path, phrase in _bad_inputs(tmp_path, flat_ground_paths[0]).items():
        # A good file beside the bad one: nothing at all may be written.
        result = run_ams("motion", "import", flat_ground_paths[0], path, "--into", library,
                         "--source", "mocap", "--split", "test")
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2, (path, result.stderr)
        assert lines[-1].startswith("error: ") and str(path) in lines[-1], lines
        assert phrase in lines[-1], (phrase, lines[-1])
        assert "Traceback" not in result.stderr
        assert {p.name: p.read_bytes() for p in library.iterdir()} == before


def test_unknown_option_values_are_clear_errors(tmp_path, flat_ground_paths):
    result = run_ams("motion", "import", flat_ground_paths[0], "--into", tmp_path / "x",
                     "--source", "dream")
    assert result.returncode == 2 and "--source must be one of" in result.stderr
    result = run_ams("motion", "ls", tmp_path / "nowhere")
    assert result.returncode == 2 and "not a motion library" in result.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_concurrent_imports_keep_every_clip(tmp_path, g1_23):
    """Two imports into one library at once: the manifest lists both writers' clips."""
    import subprocess
    import sys

    sources = []
    for k in range(2):
        folder = tmp_path / f"src{k}"
        folder.mkdir()
        for i in range(3):
            standing_clip(g1_23, frames=20 + i, name=f"w{k}_{i}").save(folder / f"w{k}_{i}.npz")
        sources.append(folder)
    lib = tmp_path / "lib"
    procs = [subprocess.Popen([sys.executable, "-m", "ams.cli", "motion", "import", str(s),
                               "--into", str(lib)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for s in sources]
    for proc in procs:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
    names = sorted(Library.open(lib).entries)
    assert names == sorted(f"w{k}_{i}" for k in range(2) for i in range(3))
    assert run_ams("motion", "check", lib).returncode == 0


def test_check_reports_clip_files_the_manifest_does_not_list(library, tmp_path, g1_23):
    import shutil

    copy = tmp_path / "lib"
    shutil.copytree(library, copy)
    standing_clip(g1_23, name="stray").save(copy / "stray.npz")
    result = run_ams("motion", "check", copy)
    assert result.returncode == 1 and "stray.npz: clip file not listed" in result.stdout


@pytest.mark.parametrize("field, value, phrase", [
    ("file", "../../etc/passwd", "not a file inside the library"),
    ("file", "/etc/passwd", "not a file inside the library"),
    ("frames", "many", "frames must be a whole number"),
    ("fps", 0, "fps must be a positive number"),
    ("split", "nope", "split must be one of"),
])
def test_a_manifest_entry_that_cannot_be_trusted_is_refused(library, tmp_path, field, value,
                                                            phrase):
    import shutil

    copy = tmp_path / "lib"
    shutil.copytree(library, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["clips"][0][field] = value
    (copy / "manifest.json").write_text(json.dumps(manifest))
    for args in (("motion", "check", copy), ("motion", "ls", copy)):
        result = run_ams(*args)
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 1 and phrase in lines[0], result.stderr
        assert "Traceback" not in result.stderr
