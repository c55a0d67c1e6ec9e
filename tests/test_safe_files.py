"""No input file runs code: crafted pickles and checkpoints are refused before anything
executes, through the library API and the real `ams` command alike."""

from __future__ import annotations

import os
import pickle

import pytest
import torch

from ams.errors import AmsError, ClipError
from ams.learn.rundir import RunDir
from ams.motion.safe_pickle import load_pickle
from tests.conftest import run_ams


def _str(text: str) -> bytes:
    data = text.encode()
    return pickle.SHORT_BINUNICODE + bytes([len(data)]) + data


def _dotted_global_exploit(marker) -> bytes:
    """Protocol 4: a dotted name below an admitted module reaches builtins.exec."""
    code = f"open({str(marker)!r}, 'w').write('ran')"
    body = (pickle.PROTO + b"\x04" + _str("numpy.dtypes")
            + _str("_add_dtype_helper.__builtins__.get") + pickle.STACK_GLOBAL
            + _str("exec") + pickle.TUPLE1 + pickle.REDUCE
            + _str(code) + pickle.TUPLE1 + pickle.REDUCE + pickle.STOP)
    return body


def _function_type_exploit(marker) -> bytes:
    """The class of a function below numpy.dtypes is FunctionType (any code, any globals)."""
    return (pickle.PROTO + b"\x04" + _str("numpy.dtypes")
            + _str("_add_dtype_helper.__class__") + pickle.STACK_GLOBAL + pickle.STOP)


class _System:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


class _Eval:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        import builtins

        return (builtins.eval, (f"open({str(self.marker)!r}, 'w')",))


def _getattr_chain(marker) -> bytes:
    """builtins.getattr applied to an admitted class: a classic way out of an allow-list."""
    return (pickle.PROTO + b"\x04" + _str("builtins") + _str("getattr") + pickle.STACK_GLOBAL
            + _str("numpy") + _str("ndarray") + pickle.STACK_GLOBAL + _str("__init__")
            + pickle.TUPLE2 + pickle.REDUCE + pickle.STOP)


def _crafted(tmp_path) -> dict[str, bytes]:
    marker = tmp_path / "marker"
    return {
        "dotted.pkl": _dotted_global_exploit(marker),
        "function_type.pkl": _function_type_exploit(marker),
        "system.pkl": pickle.dumps({"root_pos": _System(marker)}, protocol=4),
        "eval.pkl": pickle.dumps({"root_pos": _Eval(marker)}, protocol=2),
        "getattr.pkl": _getattr_chain(marker),
    }


def test_the_dotted_exploit_really_runs_code_without_the_restriction(tmp_path):
    """The crafted pickle is live ammunition: plain pickle executes it."""
    pickle.loads(_dotted_global_exploit(tmp_path / "marker"))
    assert (tmp_path / "marker").exists()


@pytest.mark.parametrize("name", ["dotted.pkl", "function_type.pkl", "system.pkl", "eval.pkl",
                                  "getattr.pkl"])
def test_crafted_pickles_are_refused_and_run_nothing(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(_crafted(tmp_path)[name])
    with pytest.raises(ClipError, match="pickle refused"):
        load_pickle(path)
    assert not (tmp_path / "marker").exists()


@pytest.mark.slow
def test_import_of_crafted_pickles_runs_nothing_from_files_or_folders(tmp_path):
    folder = tmp_path / "incoming"
    folder.mkdir()
    for name, data in _crafted(tmp_path).items():
        (folder / name).write_bytes(data)
    for source in [*sorted(folder.iterdir()), folder]:
        result = run_ams("motion", "import", source, "--into", tmp_path / "lib")
        assert result.returncode == 2, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and "refused" in lines[0]
        assert not (tmp_path / "marker").exists()
    assert not (tmp_path / "lib").exists()


class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_crafted_checkpoint_is_refused_and_runs_nothing(tmp_path):
    run = RunDir(tmp_path / "run")
    run.checkpoints.mkdir(parents=True)
    with open(run.checkpoints / "latest.pt", "wb") as handle:
        torch.save({"iteration": 3, "evil": _Payload(tmp_path / "marker")}, handle)
    with pytest.raises(AmsError, match="unreadable checkpoint"):
        run.load_checkpoint()
    assert not (tmp_path / "marker").exists()


@pytest.mark.parametrize("content", [{}, torch.zeros(3), {"algorithm": 1}])
def test_a_readable_checkpoint_that_is_not_ours_is_one_clear_error(tmp_path, content):
    run = RunDir(tmp_path / "run")
    run.checkpoints.mkdir(parents=True)
    torch.save(content, run.checkpoints / "latest.pt")
    with pytest.raises(AmsError, match="not an AMS checkpoint"):
        run.load_checkpoint()


def test_numpy_arrays_of_every_protocol_still_load(tmp_path):
    import numpy as np

    data = {"a": np.arange(6.0).reshape(2, 3), "b": np.int32(4), "c": np.array(["x"]),
            "d": np.zeros(2, dtype=[("v", "f4")])}
    for protocol in range(2, pickle.HIGHEST_PROTOCOL + 1):
        path = tmp_path / f"ok{protocol}.pkl"
        path.write_bytes(pickle.dumps(data, protocol=protocol))
        loaded = load_pickle(path)
        np.testing.assert_array_equal(loaded["a"], data["a"])
        assert loaded["b"] == 4 and loaded["c"][0] == "x"


