"""A User-Mode Linux (UML) guest that has a real SocketCAN ``vcan0``.

Many kernels the project runs on (containers, WSL2, some CI runners) have no CAN
support at all.  This module fetches Debian's ``user-mode-linux`` kernel (plus the
newer ``libc6`` it needs, and ``patchelf``/``kmod`` from the host's own suite) into
a private cache, and boots it as an ordinary process with the host's root file
system shared read-write through hostfs, so the project, its venv and ``/tmp`` are
at the same paths inside the guest.  The guest loads the CAN modules, brings up
``vcan0``, runs one command and powers off; the command's exit code comes back
through a file.

Nothing is installed system-wide and the host's apt configuration is not changed:
packages are fetched with a private apt state in a temporary directory.

CLI::

    python -m hil.uml fetch                 # fetch and cache only
    python -m hil.uml check                 # boot, check python-can over vcan0
    python -m hil.uml run [--cwd DIR] -- CMD ARGS...
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import fcntl
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

__all__ = [
    "GuestResult",
    "UmlError",
    "UmlInstall",
    "cache_dir",
    "ensure_uml",
    "main",
    "run_guest",
    "run_in_guest",
]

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

RC_TIMEOUT = 124
RC_GUEST_FAILED = 125

_KEYRING = "/usr/share/keyrings/debian-archive-keyring.gpg"
_STAMP = "wsp-uml.json"


class UmlError(RuntimeError):
    """A failure to fetch, prepare or boot the guest, with a message meant for a person."""


# --------------------------------------------------------------------------------------
# Cache
# --------------------------------------------------------------------------------------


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


def _os_release() -> dict[str, str]:
    out: dict[str, str] = {}
    for path in ("/etc/os-release", "/usr/lib/os-release"):
        try:
            text = Path(path).read_text()
        except OSError:
            continue
        for line in text.splitlines():
            key, sep, value = line.partition("=")
            if sep:
                out[key.strip()] = value.strip().strip("\"'")
        break
    return out


def _apt_source_entries() -> list[dict[str, list[str]]]:
    """The host's apt sources as dicts (deb822 and one-line formats)."""
    entries: list[dict[str, list[str]]] = []
    etc = Path("/etc/apt")
    files = [etc / "sources.list"]
    parts = etc / "sources.list.d"
    if parts.is_dir():
        files += sorted(parts.iterdir())
    for path in files:
        try:
            text = path.read_text()
        except OSError:
            continue
        if path.suffix == ".sources":
            for para in re.split(r"\n\s*\n", text):
                entry: dict[str, list[str]] = {}
                for line in para.splitlines():
                    if line.startswith("#") or ":" not in line or line[:1].isspace():
                        continue
                    key, _, value = line.partition(":")
                    entry[key.strip().lower()] = value.split()
                if entry.get("enabled", ["yes"])[0].lower() != "no":
                    entries.append(entry)
        elif path.suffix == ".list":
            for line in text.splitlines():
                m = re.match(r"^\s*(deb)\s+(?:\[([^\]]*)\]\s+)?(\S+)\s+(\S+)(.*)$", line)
                if not m:
                    continue
                entry = {"types": ["deb"], "uris": [m.group(3)], "suites": [m.group(4)]}
                entry["components"] = m.group(5).split()
                for opt in (m.group(2) or "").split():
                    k, _, v = opt.partition("=")
                    if k == "signed-by":
                        entry["signed-by"] = [v]
                entries.append(entry)
    return entries


def _debian_source() -> tuple[str, str, str]:
    """(mirror URI, host codename, keyring) for fetching Debian packages."""
    osr = _os_release()
    codename = os.environ.get("WSP_UML_HOST_SUITE") or osr.get("VERSION_CODENAME", "")
    is_debian = osr.get("ID") == "debian" or "debian" in osr.get("ID_LIKE", "").split()
    mirror = os.environ.get("WSP_UML_MIRROR", "")
    keyring = _KEYRING
    if not mirror and codename:
        for entry in _apt_source_entries():
            if "deb" not in entry.get("types", []) or codename not in entry.get("suites", []):
                continue
            uris = [u for u in entry.get("uris", []) if u.startswith(("http://", "https://"))]
            if uris:
                mirror = uris[0]
                signed = entry.get("signed-by", [])
                if signed and signed[0].startswith("/") and Path(signed[0]).exists():
                    keyring = signed[0]
                break
    if not (is_debian or os.environ.get("WSP_UML_HOST_SUITE")) or not codename or not mirror:
        raise UmlError(
            "cannot work out a Debian package mirror and the host's suite from /etc/os-release "
            "and /etc/apt/sources*.\nThe UML guest is fetched from Debian's archive with "
            "apt-get; on a Debian host this is automatic. Otherwise set WSP_UML_MIRROR "
            "(a Debian mirror URL) and WSP_UML_HOST_SUITE (a Debian codename matching the "
            "host's glibc, e.g. bookworm), or use a kernel with vcan (see `make vcan`)."
        )
    if not Path(keyring).exists():
        raise UmlError(
            f"Debian archive keyring {keyring} is missing: "
            "`apt-get install debian-archive-keyring`."
        )
    for tool in ("apt-get", "dpkg"):
        if shutil.which(tool) is None:
            raise UmlError(f"`{tool}` is not on PATH; the UML guest is fetched with apt/dpkg.")
    return mirror, codename, keyring


class _PrivateApt:
    """apt-get with its own sources, lists and cache: the host's apt state is untouched."""

    def __init__(self, work: Path, mirror: str, suites: list[str], keyring: str) -> None:
        self.work = work
        parts = work / "sources.list.d"
        prefs = work / "preferences.d"
        for d in (parts, prefs, work / "lists/partial", work / "cache/archives/partial"):
            d.mkdir(parents=True, exist_ok=True)
        (parts / "wsp-uml.sources").write_text(
            "Types: deb\n"
            f"URIs: {mirror}\n"
            f"Suites: {' '.join(suites)}\n"
            "Components: main\n"
            f"Signed-By: {keyring}\n"
        )
        self.opts = [
            "-oDir::Etc::SourceList=/dev/null",
            f"-oDir::Etc::SourceParts={parts}",
            "-oDir::Etc::Preferences=/dev/null",
            f"-oDir::Etc::PreferencesParts={prefs}",
            f"-oDir::State::Lists={work / 'lists'}",
            "-oDir::State::status=/dev/null",
            f"-oDir::Cache={work / 'cache'}",
            "-oAcquire::Retries=2",
        ]
        if os.geteuid() == 0:  # downloads land in our folders, which _apt cannot write
            self.opts.append("-oAPT::Sandbox::User=root")

    def _run(self, tool: str, args: list[str], what: str, cwd: Path | None = None) -> str:
        cmd = [tool, *self.opts, *args]
        try:
            res = subprocess.run(
                cmd,
                cwd=cwd,
                stdin=subprocess.DEVNULL,
                capture_output=True,
                text=True,
                timeout=900,
                env={**os.environ, "LC_ALL": "C", "DEBIAN_FRONTEND": "noninteractive"},
            )
        except subprocess.TimeoutExpired as exc:
            raise UmlError(f"{what}: `{tool} {' '.join(args)}` timed out") from exc
        if res.returncode != 0:
            tail = "\n".join((res.stderr or res.stdout).strip().splitlines()[-12:])
            raise UmlError(
                f"{what} failed (`{tool} {' '.join(args)}` exited {res.returncode}):\n{tail}\n"
                "Check that Debian's package archive is reachable (proxy settings in "
                "/etc/apt/apt.conf.d apply), or set WSP_UML_MIRROR / WSP_UML_SUITES."
            )
        return res.stdout

    def update(self) -> None:
        self._run("apt-get", ["-q", "--error-on=any", "update"], "downloading Debian package lists")

    def download(self, pkgs: list[str], dest: Path) -> list[Path]:
        dest.mkdir(parents=True, exist_ok=True)
        self._run("apt-get", ["-q", "download", *pkgs], f"downloading {', '.join(pkgs)}", dest)
        return sorted(dest.glob("*.deb"))


def _dpkg_x(deb: Path, dest: Path) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    res = subprocess.run(["dpkg", "-x", str(deb), str(dest)], capture_output=True, text=True)
    if res.returncode != 0:
        raise UmlError(f"unpacking {deb.name} failed: {res.stderr.strip()}")


def _deb_version(deb: Path) -> str:
    res = subprocess.run(
        ["dpkg-deb", "-f", str(deb), "Version"], capture_output=True, text=True, check=False
    )
    return res.stdout.strip()


def _say(quiet: bool, msg: str) -> None:
    if not quiet:
        print(f"wsp-uml: {msg}", file=sys.stderr, flush=True)


def _build_cache(root: Path, *, quiet: bool) -> UmlInstall:
    mirror, host_suite, keyring = _debian_source()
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
            apt = _PrivateApt(staging / "apt", mirror, [host_suite, suite], keyring)
            apt.update()
            wanted = [f"user-mode-linux/{suite}", f"libc6/{suite}"]
            wanted += [f"patchelf/{host_suite}", f"kmod/{host_suite}"]
            debs = apt.download(wanted, staging / "debs" / suite)
            versions = {deb.name.split("_")[0]: _deb_version(deb) for deb in debs}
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
            _dpkg_x(deb, unpacked / name)
        tools = staging / "tools"
        for deb in tool_debs:
            _dpkg_x(deb, tools)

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


# --------------------------------------------------------------------------------------
# Booting
# --------------------------------------------------------------------------------------


@dataclass
class GuestResult:
    """What one boot of the guest produced."""

    returncode: int
    umid: str
    boot_s: float | None  # process start until the command started in the guest
    total_s: float
    console_tail: list[str]
    timed_out: bool = False
    pid: int = 0  # of the UML kernel process; its helpers share its session id


def _guest_env(env: dict[str, str] | None) -> dict[str, str]:
    path = ["/usr/local/sbin", "/usr/local/bin", "/usr/sbin", "/usr/bin", "/sbin", "/bin"]
    if sys.prefix != sys.base_prefix:  # running in a venv: put it first
        path.insert(0, str(Path(sys.executable).parent))
    for p in os.environ.get("PATH", "").split(os.pathsep):
        if p and p not in path:
            path.append(p)
    out = {
        "PATH": os.pathsep.join(path),
        "HOME": os.environ.get("HOME") or str(Path.home()),
        "PYTHONUNBUFFERED": "1",
        "LANG": "C.UTF-8",
        "TERM": "dumb",
        "WSP_IN_UML": "1",
    }
    for key in ("USER", "LOGNAME", "TMPDIR", "VIRTUAL_ENV", "CI"):
        if os.environ.get(key):
            out[key] = os.environ[key]
    if sys.prefix != sys.base_prefix:
        out["VIRTUAL_ENV"] = sys.prefix
    out.update(env or {})
    return out


def _init_script(
    inst: UmlInstall,
    argv: list[str],
    cwd: str,
    env: dict[str, str],
    rc_file: Path,
    log_path: str | None,
    marker: str,
) -> str:
    q = shlex.quote
    lines = [
        "#!/bin/sh",
        "# Generated by hil.uml: PID 1 of a throw-away UML guest. Everything it mounts",
        "# is inside the guest; the host's files are only written through hostfs.",
        "PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin; export PATH",
        # Power off without `poweroff`: systemd's writes a wtmp record to the host's
        # /var/log/wtmp through hostfs.  sysrq first, the reboot(2) syscall as fallback.
        "off() { sync; echo o > /proc/sysrq-trigger; sleep 2;"
        f" {q(sys.executable)} -c 'import ctypes; ctypes.CDLL(None).reboot(0x4321FEDC)';"
        " sleep 5; }",
        'fail() { echo "wsp-uml: guest setup failed: $*"; off; exit 1; }',
        # `mount -n`: no utab/mtab bookkeeping on the host's /run or /etc.
        "mount -n -t proc proc /proc || fail 'mount /proc'",
        "mount -n -t sysfs sysfs /sys || fail 'mount /sys'",
        "[ -c /dev/null ] || mount -n -t devtmpfs devtmpfs /dev || fail 'mount /dev'",
        "mkdir -p /dev/shm /dev/pts",
        "mount -n -t tmpfs -o mode=1777 tmpfs /dev/shm || fail 'mount /dev/shm'",
        "mount -n -t devpts devpts /dev/pts 2>/dev/null",
        # Guest-private /run, so nothing in the guest touches the host's runtime state.
        "mount -n -t tmpfs -o mode=755 tmpfs /run || fail 'mount /run'",
    ]
    for m in CAN_MODULES:
        lines.append(f"{q(str(inst.insmod))} {q(str(inst.modules / m))} || fail 'insmod {m}'")
    lines += [
        "ip link set up dev lo || fail 'lo up'",
        "ip link add dev vcan0 type vcan || fail 'add vcan0'",
        "ip link set up dev vcan0 || fail 'vcan0 up'",
        # A second bus for `wsp hil --fault`: the firmware's side of the gateway.
        "ip link add dev vcan1 type vcan || fail 'add vcan1'",
        "ip link set up dev vcan1 || fail 'vcan1 up'",
        f"cd {q(cwd)} || fail 'cd to the working directory'",
        f"echo {q(marker + ' begin')}",
    ]
    envargs = " ".join(q(f"{k}={v}") for k, v in env.items())
    cmd = f"env -i -- {envargs} {' '.join(q(a) for a in argv)} </dev/null"
    if log_path:
        cmd += f" >{q(log_path)} 2>&1"
    lines += [
        cmd,
        "rc=$?",
        f'echo "{marker} end $rc"',
        f'echo "$rc" > {q(str(rc_file))}.tmp && mv {q(str(rc_file))}.tmp {q(str(rc_file))}',
        "off",
        "",
    ]
    return "\n".join(lines)


def _session_members(sid: int) -> list[int]:
    """Host PIDs whose session id is ``sid`` (UML and all its helper processes)."""
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2 :].split()
        # fields[0] is the state, [1] ppid, [2] pgrp, [3] session.
        if len(fields) > 3 and int(fields[3]) == sid and fields[0] != "Z":
            pids.append(int(entry))
    return pids


def _die_with_parent() -> None:  # runs in the child between fork and exec
    """The guest gets SIGTERM (which makes UML stop its helpers and exit) when the
    process that booted it dies, even by SIGKILL: no guest outlives its owner."""
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG


@contextlib.contextmanager
def _sigterm_unwinds() -> Iterator[None]:
    """In the main thread, SIGTERM raises SystemExit while the guest runs, so the
    clean-up below (stop the guest, remove its files) runs as for Ctrl-C."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    """Stop UML and every helper process it forked (they share its session)."""
    if proc.poll() is None:
        # SIGTERM makes UML kill and reap its helpers and exit at once.
        with contextlib.suppress(ProcessLookupError):
            proc.terminate()
        try:
            proc.wait(timeout=2)
        except subprocess.TimeoutExpired:
            pass
    _kill_session(proc.pid)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=5)


def _kill_session(sid: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(sid, signal.SIGKILL)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        left = _session_members(sid)
        if not left:
            return
        for pid in left:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        time.sleep(0.02)


class _Console(threading.Thread):
    """Reads the guest console: keeps a log and a tail, forwards the command's output."""

    def __init__(self, stream: IO[bytes], log: IO[bytes], marker: str, out: IO[str] | None):
        super().__init__(daemon=True, name="wsp-uml-console")
        self.stream = stream
        self.log = log
        self.begin = (marker + " begin").encode()
        self.end = (marker + " end").encode()
        self.out = out
        self.tail: collections.deque[str] = collections.deque(maxlen=40)
        self.started_at: float | None = None
        self.forwarding = False

    def run(self) -> None:
        for raw in iter(self.stream.readline, b""):
            line = raw.replace(b"\r\n", b"\n").replace(b"\r", b"")
            self.log.write(line)
            text = line.decode("utf-8", "replace")
            self.tail.append(text.rstrip("\n"))
            if line.startswith(self.begin):
                self.started_at = time.monotonic()
                self.forwarding = True
                continue
            if line.startswith(self.end):
                self.forwarding = False
                continue
            if self.forwarding and self.out is not None:
                with contextlib.suppress(Exception):
                    self.out.write(text)
                    self.out.flush()
        self.log.flush()


def run_guest(
    argv: list[str],
    *,
    cwd: str,
    env: dict[str, str] | None = None,
    timeout_s: float = 600,
    mem: str = "1G",
    log_path: str | None = None,
    stdout: IO[str] | None = None,
) -> GuestResult:
    """Boot the guest, run ``argv`` in it, and return a :class:`GuestResult`.

    See :func:`run_in_guest`; ``stdout`` is where the command's output (when not sent
    to ``log_path``) is forwarded, ``sys.stdout`` by default.
    """
    if not argv:
        raise ValueError("argv must not be empty")
    cwd_abs = os.path.abspath(cwd)
    if not os.path.isdir(cwd_abs):
        raise UmlError(f"cwd {cwd_abs} is not a directory")
    if not re.fullmatch(r"\d+[KMG]?", mem):
        raise ValueError(f"mem must look like 1G or 512M, not {mem!r}")
    inst = ensure_uml()
    out = stdout if stdout is not None else sys.stdout
    log_abs = os.path.abspath(log_path) if log_path else None

    umid = f"wsp-{os.getpid()}-{uuid.uuid4().hex[:10]}"
    marker = f"@@wsp-uml-{uuid.uuid4().hex}@@"
    work = Path(tempfile.mkdtemp(prefix=f"{umid}-"))
    if re.search(r"\s", str(work)):
        shutil.rmtree(work, ignore_errors=True)
        raise UmlError(f"temporary directory {work} has whitespace; set TMPDIR to a plain path")
    rc_file = work / "exit-code"
    init = work / "init.sh"
    init.write_text(_init_script(inst, argv, cwd_abs, _guest_env(env), rc_file, log_abs, marker))
    init.chmod(0o755)
    (work / "uml").mkdir()
    cmdline = [
        str(inst.kernel),
        f"mem={mem}",
        "root=/dev/root",
        "rootfstype=hostfs",
        "rootflags=/",
        "rw",
        f"init={init}",
        "con=null",
        "con0=fd:0,fd:1",
        f"umid={umid}",
        f"uml_dir={work / 'uml'}",
        *shlex.split(os.environ.get("WSP_UML_KERNEL_ARGS", "")),
    ]
    host_env = {k: v for k, v in os.environ.items() if not k.startswith("LD_")}
    host_env["TMPDIR"] = str(work)  # UML's memory file goes here (and is unlinked)
    t0 = time.monotonic()
    timed_out = False
    log = open(work / "console.log", "wb")  # closed in finally
    proc: subprocess.Popen[bytes] | None = None
    reader: _Console | None = None
    try:
        proc = subprocess.Popen(
            cmdline,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            cwd=str(work),
            env=host_env,
            start_new_session=True,
            preexec_fn=_die_with_parent,
        )
        assert proc.stdout is not None
        reader = _Console(proc.stdout, log, marker, None if log_abs else out)
        reader.start()
        try:
            with _sigterm_unwinds():
                proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            timed_out = True
        _stop(proc)
        reader.join(timeout=5)
        total = time.monotonic() - t0
        tail = list(reader.tail)
        boot_s = reader.started_at - t0 if reader.started_at is not None else None
        if timed_out:
            print(
                f"wsp-uml: guest command timed out after {timeout_s:g} s; killed.",
                file=sys.stderr,
            )
            return GuestResult(RC_TIMEOUT, umid, boot_s, total, tail, True, proc.pid)
        try:
            rc = int(rc_file.read_text().strip())
        except (OSError, ValueError):
            print(
                f"wsp-uml: the guest failed before reporting an exit code "
                f"(UML exited {proc.returncode}). Last console lines:",
                file=sys.stderr,
            )
            for line in tail[-25:]:
                print(f"  | {line}", file=sys.stderr)
            return GuestResult(RC_GUEST_FAILED, umid, boot_s, total, tail, False, proc.pid)
        return GuestResult(rc, umid, boot_s, total, tail, False, proc.pid)
    finally:
        # Also reached on KeyboardInterrupt or any other exception while waiting.
        if proc is not None:
            _stop(proc)
        if reader is not None:
            reader.join(timeout=5)
        if proc is not None and proc.stdout is not None:
            proc.stdout.close()
        log.close()
        shutil.rmtree(work, ignore_errors=True)


def run_in_guest(
    argv: list[str],
    *,
    cwd: str,
    env: dict[str, str] | None = None,
    timeout_s: float = 600,
    mem: str = "1G",
    log_path: str | None = None,
) -> int:
    """Run ``argv`` inside a fresh UML guest that has ``vcan0`` up; return its exit code.

    The guest's root is the host's ``/`` (hostfs), so paths are the same as on the host.
    The command runs as root in ``cwd`` with stdin ``/dev/null``, an environment of
    PATH (the current venv first), HOME, PYTHONUNBUFFERED=1, LANG, TERM=dumb plus
    ``env``; its stdout/stderr go to this process's stdout, or to ``log_path``.

    Returns the command's exit code, 124 on timeout, 125 if the guest failed before
    the command finished (the console tail is printed to stderr).  The UML process
    and all its helpers are gone when this returns, also on timeout or Ctrl-C.
    Raises :class:`UmlError` if the guest cannot be fetched.
    """
    return run_guest(
        argv, cwd=cwd, env=env, timeout_s=timeout_s, mem=mem, log_path=log_path
    ).returncode


# --------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------

#: Run inside the guest by ``check``: two buses in one process, then a ping-pong
#: between two processes; prints the round-trip statistics.
CHECK_SCRIPT = r"""
import statistics, subprocess, sys, time
import can

def bus():
    return can.Bus(interface="socketcan", channel="vcan0")

a, b = bus(), bus()
msg = can.Message(arbitration_id=0x123, data=bytes(range(8)), is_extended_id=False)
a.send(msg)
got = b.recv(timeout=2.0)
assert got is not None, "no frame received on vcan0"
assert got.arbitration_id == 0x123 and bytes(got.data) == bytes(range(8)), got
print(f"vcan0: frame sent on one socket arrived on the other: {got}")
a.shutdown(); b.shutdown()

ECHO = '''
import can
bus = can.Bus(interface="socketcan", channel="vcan0",
              can_filters=[{"can_id": 0x100, "can_mask": 0x7FF, "extended": False}])
bus.send(can.Message(arbitration_id=0x102, data=b"ready", is_extended_id=False))
while True:
    m = bus.recv(timeout=10.0)
    if m is None or bytes(m.data) == b"stop":
        break
    bus.send(can.Message(arbitration_id=0x101, data=m.data, is_extended_id=False))
bus.shutdown()
'''
N = int(sys.argv[1]) if len(sys.argv) > 1 else 500
ping = can.Bus(interface="socketcan", channel="vcan0",
               can_filters=[{"can_id": i, "can_mask": 0x7FF, "extended": False}
                            for i in (0x101, 0x102)])
child = subprocess.Popen([sys.executable, "-c", ECHO])
ready = ping.recv(timeout=30.0)
assert ready is not None and ready.arbitration_id == 0x102, ready
rtts = []
for i in range(N):
    data = i.to_bytes(4, "little")
    t = time.perf_counter()
    ping.send(can.Message(arbitration_id=0x100, data=data, is_extended_id=False))
    r = ping.recv(timeout=2.0)
    rtts.append(time.perf_counter() - t)
    assert r is not None and r.arbitration_id == 0x101 and bytes(r.data) == data, (i, r)
ping.send(can.Message(arbitration_id=0x100, data=b"stop", is_extended_id=False))
assert child.wait(timeout=10) == 0
ping.shutdown()
rtts.sort()
us = lambda q: rtts[min(len(rtts) - 1, int(q * len(rtts)))] * 1e6
print(f"ping-pong over vcan0 between two processes, {N} round trips: "
      f"median {statistics.median(rtts) * 1e6:.0f} us, p99 {us(0.99):.0f} us, "
      f"max {rtts[-1] * 1e6:.0f} us")
print("UML vcan0 check OK")
"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m hil.uml", description="UML guest with a real SocketCAN vcan0"
    )
    sub = parser.add_subparsers(dest="cmd", required=True)
    sub.add_parser("fetch", help="fetch and cache the UML kernel only")
    p_check = sub.add_parser("check", help="boot and check python-can over vcan0")
    p_check.add_argument("--round-trips", type=int, default=500)
    p_run = sub.add_parser("run", help="run a command in the guest")
    p_run.add_argument("--cwd", default=os.getcwd())
    p_run.add_argument("--timeout", type=float, default=600)
    p_run.add_argument("--mem", default="1G")
    p_run.add_argument("--log", default=None, help="send the command's output to this file")
    p_run.add_argument("command", nargs=argparse.REMAINDER)
    for p in (p_check, p_run):
        p.add_argument("-v", "--verbose", action="store_true", help="print boot timing")
    args = parser.parse_args(argv)

    try:
        if args.cmd == "fetch":
            inst = ensure_uml()
            vers = ", ".join(f"{k} {v}" for k, v in sorted(inst.versions.items()))
            print(f"UML kernel {inst.release} ready in {inst.root} ({vers})")
            return 0
        if args.cmd == "check":
            res = run_guest(
                [sys.executable, "-c", CHECK_SCRIPT, str(args.round_trips)],
                cwd=os.getcwd(),
                timeout_s=300,
            )
            cmd_timing = res.boot_s
        else:
            command = list(args.command)
            if command and command[0] == "--":
                command = command[1:]
            if not command:
                parser.error("run needs a command after --")
            res = run_guest(
                command, cwd=args.cwd, timeout_s=args.timeout, mem=args.mem, log_path=args.log
            )
            cmd_timing = res.boot_s
    except UmlError as exc:
        print(f"wsp-uml: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("wsp-uml: interrupted", file=sys.stderr)
        return 130
    if args.cmd == "check" or args.verbose:
        boot = f"{cmd_timing:.2f} s" if cmd_timing is not None else "n/a"
        print(
            f"wsp-uml: boot {boot}, total {res.total_s:.2f} s (boot + command + power-off), "
            f"exit code {res.returncode}",
            file=sys.stderr,
        )
    return res.returncode


if __name__ == "__main__":
    sys.exit(main())
