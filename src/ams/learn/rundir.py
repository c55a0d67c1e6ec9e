"""One folder per run: resolved config, checkpoints (atomic), TensorBoard events, metrics."""

from __future__ import annotations

import io
import json
import pickle
import re
from pathlib import Path

import torch

from ams.atomic import atomic_write, write_text_atomic
from ams.errors import AmsError

CONFIG = "config.json"
# What every checkpoint of ours holds (Trainer.state_dict); anything else is refused.
CHECKPOINT_KEYS = ("algorithm", "iteration", "motion_names", "config")
CHECKPOINTS = ("latest", "best")  # what `ams eval --checkpoint` may name


class RunDir:
    def __init__(self, root: str | Path):
        self.root = Path(root)

    @property
    def checkpoints(self) -> Path:
        return self.root / "checkpoints"

    @property
    def tensorboard(self) -> Path:
        return self.root / "tensorboard"

    def write_config(self, config: dict) -> None:
        write_text_atomic(self.root / CONFIG, json.dumps(config, indent=1) + "\n")

    def read_config(self) -> dict:
        path = self.root / CONFIG
        if not path.exists():
            raise AmsError(f"{self.root}: not a run folder (no {CONFIG})")
        try:
            data = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise AmsError(f"{path}: unreadable run config ({exc})") from None
        if not (isinstance(data, dict) and data.get("kind") in ("teacher", "student")
                and isinstance(data.get("train"), dict) and isinstance(data.get("motions"), str)):
            raise AmsError(f"{path}: not an AMS run config (needs kind teacher or student, "
                           "motions and a train section)")
        return data

    @staticmethod
    def _write_state(state: dict, *targets: Path) -> None:
        """Serialise ``state`` once and write it to each target, atomically."""
        buffer = io.BytesIO()
        torch.save(state, buffer)
        for target in targets:
            with atomic_write(target) as handle:
                handle.write(buffer.getvalue())

    def save_checkpoint(self, state: dict, iteration: int) -> Path:
        path = self.checkpoints / f"model_{iteration:06d}.pt"
        self._write_state(state, path, self.checkpoints / "latest.pt")
        return path

    def latest_checkpoint(self) -> Path:
        latest = self.checkpoints / "latest.pt"
        if latest.exists():
            return latest
        found = sorted(self.checkpoints.glob("model_*.pt"),
                       key=lambda p: int(re.sub(r"\D", "", p.stem) or 0))
        if not found:
            raise AmsError(f"{self.root}: no checkpoint to resume from")
        return found[-1]

    def save_best(self, state: dict, score: dict) -> None:
        """The checkpoint whose frame-0 evaluation on the training clips is the best so far
        (``score``: iteration, success and frames tracked, written beside it)."""
        self._write_state(state, self.checkpoints / "best.pt")
        write_text_atomic(self.checkpoints / "best.json", json.dumps(score, indent=1) + "\n")

    def checkpoint_path(self, which: str = "latest") -> Path:
        """``latest`` (the run's last state), ``best`` (its best frame-0 evaluation) or an
        iteration number whose periodic checkpoint exists (``550`` → model_000550.pt)."""
        if which.isdigit():
            path = self.checkpoints / f"model_{int(which):06d}.pt"
            if not path.exists():
                saved = sorted(int(re.sub(r"\D", "", p.stem)) for p in
                               self.checkpoints.glob("model_*.pt"))
                raise AmsError(f"{path}: no checkpoint of iteration {int(which)} "
                               f"(saved: {', '.join(map(str, saved)) or 'none'})")
            return path
        if which not in CHECKPOINTS:
            raise AmsError(f"--checkpoint must be one of {', '.join(CHECKPOINTS)} or an "
                           f"iteration number, got {which!r}")
        if which == "latest":
            return self.latest_checkpoint()
        best = self.checkpoints / "best.pt"
        if not best.exists():
            raise AmsError(f"{self.root}: no best checkpoint (the run logged no frame-0 "
                           "evaluation; train with eval_interval > 0)")
        return best

    def best_score(self) -> dict | None:
        path = self.checkpoints / "best.json"
        return json.loads(path.read_text()) if path.exists() else None

    def has_checkpoint(self) -> bool:
        return (self.checkpoints / "latest.pt").exists() or any(
            self.checkpoints.glob("model_*.pt"))

    def remove_stale_temporaries(self) -> None:
        """Temporary files of writes a kill interrupted (atomic_write's ``.name.*.tmp``)."""
        for folder in (self.root, self.checkpoints):
            for path in folder.glob(".*.tmp"):
                path.unlink(missing_ok=True)

    def truncate_logs(self, iteration: int) -> None:
        """Drop log rows after ``iteration``: a resumed run writes them again."""
        for name in ("metrics.jsonl", "sampling_history.jsonl"):
            path = self.root / name
            if not path.exists():
                continue
            kept = [line for line in path.read_text().splitlines(keepends=True)
                    if line.strip() and _row_iteration(line) <= iteration]
            write_text_atomic(path, "".join(kept))

    def load_checkpoint(self, path: Path | None = None) -> dict:
        """Tensors and plain containers only (``weights_only``): a crafted file cannot run
        code, and one that is readable but not ours is one clear error."""
        path = path or self.latest_checkpoint()
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:
            reason = str(exc).splitlines()[0] if isinstance(exc, pickle.UnpicklingError) \
                else type(exc).__name__
            raise AmsError(f"{path}: unreadable checkpoint ({reason[:160]})") from None
        missing = [k for k in CHECKPOINT_KEYS if not isinstance(state, dict) or k not in state]
        if missing or not isinstance(state.get("algorithm"), dict):
            raise AmsError(f"{path}: not an AMS checkpoint (missing "
                           f"{', '.join(missing) or 'the model weights'})")
        return state

    def write_adaptive(self, names: list[str], probs: torch.Tensor,
                       sigma: dict[str, torch.Tensor]) -> None:
        """The adaptive state in readable form, beside the checkpoints."""
        data = {"motions": [
            {"name": n, "sampling_prob": float(probs[i]),
             "sigma": {k: v[i].tolist() for k, v in sigma.items()}}
            for i, n in enumerate(names)]}
        write_text_atomic(self.root / "adaptive_state.json", json.dumps(data, indent=1) + "\n")

    def append_metrics(self, row: dict) -> None:
        """One JSON line per iteration: the learning curve, readable without TensorBoard."""
        self.append_line("metrics.jsonl", row)

    def append_line(self, name: str, row: dict) -> None:
        with open(self.root / name, "a") as handle:
            handle.write(json.dumps(row) + "\n")


def _row_iteration(line: str) -> float:
    try:
        return float(json.loads(line).get("iteration", float("inf")))
    except (json.JSONDecodeError, AttributeError, TypeError, ValueError):
        return float("inf")  # a torn last line of a killed run
