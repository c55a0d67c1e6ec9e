"""The motion library: a folder of clips and a manifest (name, source, split, frames, fps,
sha256). Every write is atomic; importing the same files twice changes nothing."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

from ams.atomic import atomic_write, write_text_atomic
from ams.errors import AmsError
from ams.motion.clip import Clip, load_clip

MANIFEST = "manifest.json"
LOCK = ".lock"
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


def _entry_problem(entry: Entry) -> str | None:
    """Why a manifest entry cannot be trusted (a file outside the library, bad numbers)."""
    file = Path(str(entry.file))
    if file.is_absolute() or len(file.parts) != 1 or file.name in ("", ".", ".."):
        return f"file {entry.file!r} is not a file inside the library"
    if not isinstance(entry.frames, int) or isinstance(entry.frames, bool) or entry.frames < 2:
        return f"frames must be a whole number ≥ 2, got {entry.frames!r}"
    if not isinstance(entry.fps, int | float) or not math.isfinite(entry.fps) or entry.fps <= 0:
        return f"fps must be a positive number, got {entry.fps!r}"
    if entry.split not in SPLITS:
        return f"split must be one of {', '.join(SPLITS)}, got {entry.split!r}"
    return None


class Library:
    """A folder of clips with its manifest. Writers (import, synth, retarget) may run at
    once: ``save`` takes the library's lock, re-reads the manifest and merges in only the
    entries this writer added, so no writer's clips are lost."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        if self.root.exists() and not self.root.is_dir():
            raise AmsError(f"{self.root}: is a file, not a library folder")
        self.entries: dict[str, Entry] = self._read_manifest()
        self._changed: set[str] = set()

    def _read_manifest(self) -> dict[str, Entry]:
        manifest = self.root / MANIFEST
        if not manifest.exists():
            return {}
        if not manifest.is_file():
            raise AmsError(f"{manifest}: not a file")
        try:
            data = json.loads(manifest.read_text())
            entries = {e["name"]: Entry(**e) for e in data["clips"]}
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError,
                AttributeError) as exc:
            raise AmsError(f"{manifest}: not a valid library manifest ({exc})") from None
        for entry in entries.values():
            problem = _entry_problem(entry)
            if problem:
                raise AmsError(f"{manifest}: clip {entry.name!r}: {problem}")
        return entries

    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        self.root.mkdir(parents=True, exist_ok=True)
        with open(self.root / LOCK, "a") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    @classmethod
    def open(cls, root: str | Path) -> Library:
        root = Path(root)
        if not (root / MANIFEST).exists():
            raise AmsError(f"{root}: not a motion library (no {MANIFEST})")
        return cls(root)

    def path(self, name: str) -> Path:
        return self.root / self.entries[name].file

    def unlisted_files(self) -> list[str]:
        """Clip files in the folder that the manifest does not list."""
        listed = {e.file for e in self.entries.values()}
        return sorted(p.name for p in self.root.glob("*.npz") if p.name not in listed)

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
        self._changed.add(clip.name)
        return entry, True

    def save(self) -> None:
        """Merge this writer's entries into the manifest on disk, under the lock."""
        with self._locked():
            merged = self._read_manifest()
            merged.update({name: self.entries[name] for name in self._changed})
            data = {"version": MANIFEST_VERSION,
                    "clips": [asdict(e) for e in sorted(merged.values(), key=lambda e: e.name)]}
            write_text_atomic(self.root / MANIFEST, json.dumps(data, indent=1) + "\n")
        self.entries = merged
        self._changed.clear()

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

    def checked_clip(self, entry: Entry) -> tuple[Clip | None, list[str]]:
        """The entry's clip and its problems: the manifest's (file, checksum), then every
        rule of ``ams motion check`` and the manifest's frames and fps. No clip if any."""
        from ams.motion.validate import check_clip

        problems = self.verify_entry(entry)
        if problems:
            return None, problems
        try:
            clip = load_clip(self.path(entry.name))
        except AmsError as exc:
            return None, [str(exc)]
        problems = check_clip(clip)
        if clip.frames != entry.frames or abs(clip.fps - entry.fps) > 1e-9:
            problems.append("frames or fps differ from the manifest")
        return (None if problems else clip), problems

    def check(self) -> tuple[list[Clip], list[str], int]:
        """Every entry checked, and clip files the manifest does not list: (valid clips,
        one line per problem, files checked)."""
        valid, problems = [], []
        for entry in self.entries.values():
            clip, found = self.checked_clip(entry)
            valid += [clip] if clip else []
            problems += [f"{entry.name}: {p}" for p in found]
        unlisted = self.unlisted_files()
        problems += [f"{name}: clip file not listed in {MANIFEST} (a lost import?)"
                     for name in unlisted]
        return valid, problems, len(self.entries) + len(unlisted)
