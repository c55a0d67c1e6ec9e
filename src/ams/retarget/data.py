"""Real human MoCap for tests and benchmarks: CMU BVH clips from Debian's assimp-testmodels.

Fetched once at set-up without root (``apt-get download`` + ``dpkg -x``), checked against a
pinned sha256, and only the BVH folder and the copyright file are kept in the asset cache.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ams.assets import HOLOSOMA_RETARGETING, CachedAsset, require, sha256_file
from ams.errors import AmsError


@dataclass(frozen=True)
class DebAsset(CachedAsset):
    """A pinned Debian package and the folder of it we keep."""

    member_dir: str = ""

    @property
    def deb_name(self) -> str:
        return f"{self.package}_{self.version.replace(':', '%3a')}_all.deb"


# CMU MoCap subject 1 (01_01 forward jumps, 01_03 climbing and hanging; 31 joints, 120 fps)
# and a 20-joint boxing clip, BSD-3-clause (Open Asset Import Library test models).
ASSIMP_TESTMODELS = DebAsset(
    key="assimp-testmodels-5.2.5",
    package="assimp-testmodels",
    version="5.2.5~ds0-1",
    sha256="526f326186000cd6f631ea806128548a7d3d391abd8149fddc5c4c8513e80b8a",
    member_dir="usr/share/assimp/models/BVH",
    license_member="usr/share/doc/assimp-testmodels/copyright",
)


def _run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    except FileNotFoundError:
        raise AmsError(f"`{cmd[0]}` is not installed (needed to fetch Debian assets)") from None


def fetch_deb(asset: DebAsset = ASSIMP_TESTMODELS, deb: Path | None = None,
              force: bool = False) -> Path:
    """Make ``asset`` available in the cache; return its root. Idempotent."""
    if asset.stamp.exists() and not force:
        return asset.root
    with tempfile.TemporaryDirectory(prefix="ams-fetch-") as tmp:
        work = Path(tmp)
        if deb is None:
            spec = f"{asset.package}={asset.version}"
            result = _run(["apt-get", "download", spec], work)
            if result.returncode != 0:  # a fresh machine has no package lists yet
                _run(["apt-get", "update", "-qq"], work)
                result = _run(["apt-get", "download", spec], work)
            found = sorted(work.glob(f"{asset.package}_*.deb"))
            if result.returncode != 0 or not found:
                tail = (result.stderr or result.stdout).strip().splitlines()[-1:] or ["-"]
                raise AmsError(f"could not download {asset.package}={asset.version}: "
                               f"{tail[0]} (try `apt-get update` first)")
            deb = found[0]
        digest = sha256_file(deb)
        if digest != asset.sha256:
            raise AmsError(f"{deb}: sha256 {digest} does not match the pinned {asset.sha256}")
        unpacked = work / "unpacked"
        result = _run(["dpkg", "-x", str(deb), str(unpacked)], work)
        if result.returncode != 0 or not (unpacked / asset.member_dir).is_dir():
            raise AmsError(f"dpkg -x {deb} failed: {result.stderr.strip()[-200:]}")
        staging = work / "staging"
        shutil.copytree(unpacked / asset.member_dir, staging)
        shutil.copy(unpacked / asset.license_member, staging / "LICENSE")
        (staging / ".complete").write_text(f"{asset.package}={asset.version} {digest}\n")
        if asset.root.exists():
            shutil.rmtree(asset.root)
        asset.root.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(staging), str(asset.root))
    return asset.root


def cmu_bvh(name: str = "01_01") -> Path:
    """A real CMU BVH clip from the cache, or a one-line error saying how to fetch it."""
    if not ASSIMP_TESTMODELS.stamp.exists():
        raise AmsError(f"{ASSIMP_TESTMODELS.package} BVH clips are not in "
                       f"{ASSIMP_TESTMODELS.root}; run `ams fetch` once")
    return ASSIMP_TESTMODELS.root / f"{name}.bvh"


def joint_demos() -> list[Path]:
    """holosoma-retargeting's joint-position demos (.npy MoCap climbs, .pt OMOMO)."""
    root = require(HOLOSOMA_RETARGETING)
    return sorted(root.rglob("*.npy")) + sorted(root.rglob("*.pt"))
