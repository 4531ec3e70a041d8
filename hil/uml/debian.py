"""Debian packages for the guest, fetched without touching the host's apt state.

The mirror and the host's suite come from ``/etc/os-release`` and the host's apt
sources (or ``WSP_UML_MIRROR`` / ``WSP_UML_HOST_SUITE``); ``apt-get`` then runs with
its own sources, lists and cache in a folder of ours, and ``dpkg -x`` unpacks a
package without installing it.  Nothing is installed system-wide.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

from hil.uml.errors import UmlError

__all__ = ["KEYRING", "PrivateApt", "deb_version", "debian_source", "dpkg_x"]

#: Debian's archive keyring, used unless the host's apt source names another.
KEYRING = "/usr/share/keyrings/debian-archive-keyring.gpg"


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


def debian_source() -> tuple[str, str, str]:
    """(mirror URI, host codename, keyring) for fetching Debian packages."""
    osr = _os_release()
    codename = os.environ.get("WSP_UML_HOST_SUITE") or osr.get("VERSION_CODENAME", "")
    is_debian = osr.get("ID") == "debian" or "debian" in osr.get("ID_LIKE", "").split()
    mirror = os.environ.get("WSP_UML_MIRROR", "")
    keyring = KEYRING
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


class PrivateApt:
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


def dpkg_x(deb: Path, dest: Path) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    res = subprocess.run(["dpkg", "-x", str(deb), str(dest)], capture_output=True, text=True)
    if res.returncode != 0:
        raise UmlError(f"unpacking {deb.name} failed: {res.stderr.strip()}")


def deb_version(deb: Path) -> str:
    res = subprocess.run(
        ["dpkg-deb", "-f", str(deb), "Version"], capture_output=True, text=True, check=False
    )
    return res.stdout.strip()
