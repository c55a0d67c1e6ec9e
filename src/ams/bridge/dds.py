"""CycloneDDS 0.10.2, the version unitree_sdk2 speaks (Python CycloneDDS 11 does not exchange
data with it): Debian's 0.10.2 libraries unpacked into the asset cache without root, the
Python binding of the same version built against them (`ams robot setup`), and loaded from
there without LD_LIBRARY_PATH (the libraries are preloaded in dependency order)."""

from __future__ import annotations

import ctypes
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ams.assets import _run, cache_dir, sha256_file
from ams.errors import AmsError, last_line

CYCLONEDDS_VERSION = "0.10.2"


@dataclass(frozen=True)
class Package:
    name: str
    version: str
    sha256: str  # of the amd64 .deb


PACKAGES = (
    Package("libddsc0debian", "0.10.2-2",
            "a61de1716fa4e0d66fe279ab312b9a224d5246a48fa228a61621f26258186f50"),
    Package("libcycloneddsidl0", "0.10.2-2",
            "91834645e26741000de841aee451c868a3b1b2575998c8ca4bf60461e3fe8493"),
    Package("cyclonedds-dev", "0.10.2-2",
            "cca856be07da2ca6362b637559b3d086ce589a9046493d556439fcf26ca2637b"),
    # idlc: the binding's build looks for it under CYCLONEDDS_HOME/bin.
    Package("cyclonedds-tools", "0.10.2-2",
            "be75caeab68e88e7cc71c10736eb7cc24268c48b3e8e3e362e8e242091b51122"),
    Package("libiceoryx-platform2", "2.0.3+dfsg-1",
            "d4e58a31af5680ad55e7ba70d5490bd3f94c5339e6fbd89c82a0ee3aeb6eb6cc"),
    Package("libiceoryx-hoofs2", "2.0.3+dfsg-1",
            "7ffe595c24fc09029666f8829ed37b276e626c0dde9a22b9ab16e1604412299f"),
    Package("libiceoryx-posh2", "2.0.3+dfsg-1",
            "f04d14af48de06bf38bea9fddb5de04c4efae46eff0ba0831585894c8bd84dab"),
    Package("libiceoryx-binding-c2", "2.0.3+dfsg-1",
            "35f7f7d7876b0ef403e45f848712701a7bd2e7c7135b6f289c4a80aa0f2a56f0"),
)
# Loaded in this order, each before what links to it.
PRELOAD = ("libiceoryx_platform.so.2", "libiceoryx_hoofs.so.2", "libiceoryx_posh.so.2",
           "libiceoryx_binding_c.so.2", "libddsc.so.0debian", "libcycloneddsidl.so.0")
MULTIARCH = "x86_64-linux-gnu"


def prefix() -> Path:
    """The install prefix the binding is built against (include, lib, bin)."""
    return cache_dir() / f"cyclonedds-{CYCLONEDDS_VERSION}"


def _library_dir() -> Path:
    return prefix() / "root" / "usr" / "lib" / MULTIARCH


def _unpack_packages() -> None:
    root = prefix() / "root"
    stamp = prefix() / ".unpacked"
    wanted = " ".join(f"{p.name}={p.version}" for p in PACKAGES) + "\n"
    if stamp.exists() and stamp.read_text() == wanted:
        return
    if platform.machine() != "x86_64":
        raise AmsError(f"the bridge's Debian packages are pinned for amd64, this machine is "
                       f"{platform.machine()}")
    with tempfile.TemporaryDirectory(prefix="ams-dds-") as tmp:
        work = Path(tmp)
        specs = [f"{p.name}={p.version}" for p in PACKAGES]
        result = _run(["apt-get", "download", *specs], work)
        if result.returncode != 0:  # a fresh machine has no package lists yet
            _run(["apt-get", "update", "-qq"], work)
            result = _run(["apt-get", "download", *specs], work)
        if result.returncode != 0:
            why = last_line(result.stderr or result.stdout)
            raise AmsError(f"could not download CycloneDDS {CYCLONEDDS_VERSION}: {why}")
        if root.exists():
            shutil.rmtree(root)
        root.mkdir(parents=True)
        for package in PACKAGES:
            deb = next(work.glob(f"{package.name}_*.deb"))
            digest = sha256_file(deb)
            if digest != package.sha256:
                raise AmsError(f"{deb.name}: sha256 {digest} does not match the pinned "
                               f"{package.sha256}")
            unpacked = _run(["dpkg", "-x", str(deb), str(root)], work)
            if unpacked.returncode != 0:
                raise AmsError(f"dpkg -x {deb.name} failed: {unpacked.stderr.strip()[-200:]}")
    home = prefix() / "home"
    home.mkdir(parents=True, exist_ok=True)
    for name, target in (("include", root / "usr" / "include"), ("bin", root / "usr" / "bin"),
                         ("lib", _library_dir())):
        link = home / name
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(target)
    stamp.write_text(wanted)


def installed() -> bool:
    """Whether the binding of the right version is importable in this interpreter."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("cyclonedds") == CYCLONEDDS_VERSION
    except PackageNotFoundError:
        return False


def setup() -> Path:
    """Unpack the libraries and build the binding against them (idempotent)."""
    _unpack_packages()
    if not installed():
        env = dict(os.environ, CYCLONEDDS_HOME=str(prefix() / "home"),
                   CFLAGS=f"-I{prefix() / 'root' / 'usr' / 'include' / MULTIARCH}")
        result = subprocess.run([sys.executable, "-m", "pip", "install", "--no-cache-dir",
                                 f"cyclonedds=={CYCLONEDDS_VERSION}"],
                                env=env, capture_output=True, text=True)
        if result.returncode != 0:
            why = last_line(result.stderr or result.stdout)
            raise AmsError(f"building cyclonedds=={CYCLONEDDS_VERSION} failed: {why}")
    return prefix()


_loaded = False


def load() -> None:
    """Make ``import cyclonedds`` work in this process, or say how to set it up."""
    global _loaded
    if _loaded:
        return
    if not installed() or not (prefix() / ".unpacked").exists():
        raise AmsError("the robot bridge needs CycloneDDS 0.10.2: run `ams robot setup` once")
    for name in PRELOAD:
        ctypes.CDLL(str(_library_dir() / name), mode=ctypes.RTLD_GLOBAL)
    os.environ["CYCLONEDDS_HOME"] = str(prefix() / "home")
    _loaded = True


def loopback_config(interface: str) -> str:
    """CycloneDDS configuration that keeps the traffic on one network interface."""
    return ("<CycloneDDS><Domain id=\"any\"><General><Interfaces>"
            f"<NetworkInterface name=\"{interface}\" priority=\"default\" "
            "multicast=\"default\"/></Interfaces></General></Domain></CycloneDDS>")
