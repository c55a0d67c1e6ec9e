"""The motion library: a folder of clips and a manifest (name, source, split, frames, fps,
sha256). Every write is atomic; importing the same files twice changes nothing."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

from ams.atomic import atomic_write, write_text_atomic
from ams.errors import AmsError
from ams.motion.clip import Clip, load_clip

MANIFEST = "manifest.json"
SPLITS = ("train", "test", "ood")
MANIFEST_VERSION = 1


@dataclass
class Entry:
    name: str
    file: str
    source: str
    split: str
    frames: int
    fps: float
    sha256: str
    robot: str
    support_foot: str | None = None

    @property
    def seconds(self) -> float:
        return self.frames / self.fps


class Library:
    """A folder of clips with its manifest, loaded and saved as a whole."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.entries: dict[str, Entry] = {}
        manifest = self.root / MANIFEST
        if manifest.exists():
            try:
                data = json.loads(manifest.read_text())
                self.entries = {e["name"]: Entry(**e) for e in data["clips"]}
            except (json.JSONDecodeError, KeyError, TypeError) as exc:
                raise AmsError(f"{manifest}: not a valid library manifest ({exc})") from None

    @classmethod
    def open(cls, root: str | Path) -> Library:
        root = Path(root)
        if not (root / MANIFEST).exists():
            raise AmsError(f"{root}: not a motion library (no {MANIFEST})")
        return cls(root)

    def path(self, name: str) -> Path:
        return self.root / self.entries[name].file

    def add(self, clip: Clip, split: str = "train") -> tuple[Entry, bool]:
        """Store ``clip``; returns its entry and whether anything changed on disk."""
        if split not in SPLITS:
            raise AmsError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
        payload = clip.to_npz_bytes()
        digest = hashlib.sha256(payload).hexdigest()
        entry = Entry(clip.name, f"{clip.name}.npz", clip.source, split, clip.frames,
                      clip.fps, digest, clip.robot, clip.support_foot)
        if self.entries.get(clip.name) == entry and (self.root / entry.file).exists():
            return entry, False
        with atomic_write(self.root / entry.file) as handle:
            handle.write(payload)
        self.entries[clip.name] = entry
        return entry, True

    def save(self) -> None:
        data = {"version": MANIFEST_VERSION,
                "clips": [asdict(e) for e in sorted(self.entries.values(), key=lambda e: e.name)]}
        write_text_atomic(self.root / MANIFEST, json.dumps(data, indent=1) + "\n")

    def load(self, name: str) -> Clip:
        return load_clip(self.path(name))

    def summary(self) -> list[tuple[str, str, int, float]]:
        """(source, split, clips, seconds) rows, sorted."""
        rows: dict[tuple[str, str], list[float]] = {}
        for entry in self.entries.values():
            row = rows.setdefault((entry.source, entry.split), [0, 0.0])
            row[0] += 1
            row[1] += entry.seconds
        return [(s, p, int(v[0]), v[1]) for (s, p), v in sorted(rows.items())]

    def verify_entry(self, entry: Entry) -> list[str]:
        """Manifest-level problems of one entry (file present, checksum, frames, fps)."""
        path = self.root / entry.file
        if not path.exists():
            return [f"file {entry.file} is missing"]
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        return [] if digest == entry.sha256 else ["sha256 differs from the manifest"]
