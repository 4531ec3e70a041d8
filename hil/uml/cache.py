"""The cache of a ready-to-boot UML kernel: where it is, what is in it, filling it once.

``ensure_uml`` returns the cached install, or fetches Debian's ``user-mode-linux``
kernel (and the newer ``libc6`` it needs, with ``patchelf``/``kmod`` from the host's
own suite; see ``hil.uml.debian``), keeps only the CAN modules, points the kernel at
that libc with patchelf and moves everything into place under a lock, the stamp
file last.  A second call, from any process, finds the stamp and fetches nothing.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from hil.uml.debian import PrivateApt, deb_version, debian_source, dpkg_x
from hil.uml.errors import UmlError

__all__ = ["CAN_MODULES", "UmlInstall", "cache_dir", "ensure_uml"]

#: Bumped whenever the cache layout changes, so old caches are rebuilt.
CACHE_LAYOUT = 1
#: Debian suites tried, in order, for ``user-mode-linux`` and ``libc6``
#: (override with ``WSP_UML_SUITES="unstable testing"``).
DEFAULT_SUITES = ("testing", "unstable")
#: Oldest UML kernel major version known to boot on CPUs with AMX (6.x panics when
#: init starts: "ptrace set fp regs failed, errno = 14").
MIN_UML_MAJOR = 7
#: Modules loaded in the guest, relative to ``.../modules/<release>/kernel``.
CAN_MODULES = (
    "net/can/can.ko",
    "net/can/can-raw.ko",
    "drivers/net/can/dev/can-dev.ko",
    "drivers/net/can/vcan.ko",
)
#: Module subtrees kept in the cache (the rest of the 170 MB tree is dropped).
KEPT_MODULE_DIRS = ("net/can", "drivers/net/can")

_STAMP = "wsp-uml.json"


def cache_dir() -> Path:
    """``$WSP_UML_CACHE`` if set, else ``${XDG_CACHE_HOME:-~/.cache}/wsp-uml``."""
    explicit = os.environ.get("WSP_UML_CACHE")
    if explicit:
        return Path(explicit).expanduser().absolute()
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(xdg).expanduser().absolute() / "wsp-uml"


@dataclass(frozen=True)
class UmlInstall:
    """A ready-to-boot UML kernel in the cache."""

    root: Path
    kernel: Path  # the patched linux.uml
    modules: Path  # .../modules/<release>/kernel
    insmod: Path
    versions: dict[str, str] = field(default_factory=dict)
    suite: str = ""

    @property
    def release(self) -> str:
        return self.modules.parent.name


def _load_install(root: Path) -> UmlInstall | None:
    stamp = root / _STAMP
    try:
        meta = json.loads(stamp.read_text())
    except (OSError, ValueError):
        return None
    if meta.get("layout") != CACHE_LAYOUT:
        return None
    inst = UmlInstall(
        root=root,
        kernel=root / meta["kernel"],
        modules=root / meta["modules"],
        insmod=root / meta["insmod"],
        versions=dict(meta.get("versions", {})),
        suite=str(meta.get("suite", "")),
    )
    needed = [inst.kernel, inst.insmod] + [inst.modules / m for m in CAN_MODULES]
    if not all(p.exists() for p in needed):
        return None
    return inst


@contextlib.contextmanager
def _locked(root: Path) -> Iterator[None]:
    root.mkdir(parents=True, exist_ok=True)
    with open(root / ".lock", "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            print(f"wsp-uml: waiting for another process to fill {root} ...", file=sys.stderr)
            fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def ensure_uml(*, quiet: bool = False) -> UmlInstall:
    """Return the cached UML install, fetching and preparing it on first use.

    Safe to call from several processes at once (a lock file serialises them);
    a second call finds the cache and fetches nothing.
    """
    root = cache_dir()
    inst = _load_install(root)
    if inst is not None:
        return inst
    with _locked(root):
        inst = _load_install(root)  # someone else may have filled it meanwhile
        if inst is not None:
            return inst
        return _build_cache(root, quiet=quiet)


def _say(quiet: bool, msg: str) -> None:
    if not quiet:
        print(f"wsp-uml: {msg}", file=sys.stderr, flush=True)


def _build_cache(root: Path, *, quiet: bool) -> UmlInstall:
    mirror, host_suite, keyring = debian_source()
    suites = (os.environ.get("WSP_UML_SUITES") or " ".join(DEFAULT_SUITES)).split()
    _say(quiet, f"fetching user-mode-linux into {root} (once; about 40 MB) ...")
    t0 = time.monotonic()
    # Everything is built in a staging folder and only then moved into place.
    for stale in root.glob(".staging-*"):
        shutil.rmtree(stale, ignore_errors=True)
    staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=root))
    try:
        # The host's suite (for patchelf and kmod) plus one guest suite at a time.
        chosen = ""
        found: dict[str, str] = {}
        debs: list[Path] = []
        versions: dict[str, str] = {}
        for suite in suites:
            apt = PrivateApt(staging / "apt", mirror, [host_suite, suite], keyring)
            apt.update()
            wanted = [f"user-mode-linux/{suite}", f"libc6/{suite}"]
            wanted += [f"patchelf/{host_suite}", f"kmod/{host_suite}"]
            debs = apt.download(wanted, staging / "debs" / suite)
            versions = {deb.name.split("_")[0]: deb_version(deb) for deb in debs}
            ver = found[suite] = versions.get("user-mode-linux", "")
            if ver.split(".")[0].isdigit() and int(ver.split(".")[0]) >= MIN_UML_MAJOR:
                chosen = suite
                break
        if not chosen:
            raise UmlError(
                f"no user-mode-linux >= {MIN_UML_MAJOR} in Debian suites {suites} "
                f"(found {found}); set WSP_UML_SUITES to a suite that has one."
            )
        guest_debs = [d for d in debs if d.name.startswith(("user-mode-linux_", "libc6_"))]
        tool_debs = [d for d in debs if d not in guest_debs]

        # Unpack.
        unpacked = staging / "unpacked"
        for deb in guest_debs:
            name = deb.name.split("_")[0]
            dpkg_x(deb, unpacked / name)
        tools = staging / "tools"
        for deb in tool_debs:
            dpkg_x(deb, tools)

        final = staging / "final"
        (final / "bin").mkdir(parents=True)
        # glibc for the UML binary.
        libdir_src = unpacked / "libc6/usr/lib/x86_64-linux-gnu"
        if not (libdir_src / "ld-linux-x86-64.so.2").exists():
            raise UmlError("unexpected libc6 package layout (no ld-linux-x86-64.so.2)")
        shutil.copytree(libdir_src, final / "libc", symlinks=True)
        # Kernel modules: only the CAN subtrees.
        mod_base = unpacked / "user-mode-linux/usr/lib/uml/modules"
        releases = sorted(p.name for p in mod_base.iterdir() if (p / "kernel").is_dir())
        if not releases:
            raise UmlError(f"no kernel modules folder under {mod_base}")
        release = releases[-1]
        for sub in KEPT_MODULE_DIRS:
            src = mod_base / release / "kernel" / sub
            if src.is_dir():
                shutil.copytree(src, final / "modules" / release / "kernel" / sub, symlinks=True)
        for m in CAN_MODULES:
            if not (final / "modules" / release / "kernel" / m).exists():
                raise UmlError(f"module {m} missing from user-mode-linux {release}")
        # Tools from the host's suite (they use the host's glibc).
        shutil.copy2(tools / "usr/bin/patchelf", final / "bin/patchelf")
        shutil.copy2(tools / "bin/kmod", final / "bin/kmod")
        os.symlink("kmod", final / "bin/insmod")

        # The kernel binary, pointed at the newer glibc.  Paths are those of the final
        # location (root/...), so the patch is done after deciding it, before the move.
        kernel_src = unpacked / "user-mode-linux/usr/bin/linux.uml"
        shutil.copy2(kernel_src, final / "bin/linux.uml")
        libdir_final = root / "libc"
        res = subprocess.run(
            [
                str(final / "bin/patchelf"),
                "--set-interpreter",
                str(libdir_final / "ld-linux-x86-64.so.2"),
                "--set-rpath",
                str(libdir_final),
                str(final / "bin/linux.uml"),
            ],
            capture_output=True,
            text=True,
        )
        if res.returncode != 0:
            raise UmlError(f"patchelf on linux.uml failed: {res.stderr.strip()}")

        # Move into place (under the lock), stamp last.
        for name in ("bin", "libc", "modules"):
            target = root / name
            if target.exists() or target.is_symlink():
                shutil.rmtree(target)
            os.replace(final / name, target)
        meta = {
            "layout": CACHE_LAYOUT,
            "kernel": "bin/linux.uml",
            "modules": f"modules/{release}/kernel",
            "insmod": "bin/insmod",
            "suite": chosen,
            "host_suite": host_suite,
            "versions": versions,
            "fetched": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        tmp_stamp = root / (_STAMP + ".tmp")
        tmp_stamp.write_text(json.dumps(meta, indent=2) + "\n")
        os.replace(tmp_stamp, root / _STAMP)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    inst = _load_install(root)
    if inst is None:
        raise UmlError(f"cache at {root} is incomplete after fetching")
    _say(
        quiet,
        f"cached user-mode-linux {versions.get('user-mode-linux')} ({chosen}), "
        f"libc6 {versions.get('libc6')}, kernel {release} in {time.monotonic() - t0:.1f} s",
    )
    return inst
