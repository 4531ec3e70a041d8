"""The controller core is pure: its modules import no I/O, clock, bus or numpy.

Parses the source of every core module (no import needed to judge it) and checks each
import statement, at any depth, including those under ``if TYPE_CHECKING:``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

FIRMWARE = Path(__file__).resolve().parent.parent / "firmware"
CORE_MODULES = (
    "core", "fixed", "faults", "state", "wheel_speed", "estimator", "slide_logic", "safety",
    "adaptive", "tick_start", "tick_end",
)  # fmt: skip
FORBIDDEN = {
    "time", "socket", "cantools", "can", "plant_sim", "numpy", "hil", "can_dbc",
    "os", "sys", "io", "pathlib", "tomllib", "random", "threading", "multiprocessing",
    "subprocess", "datetime", "logging", "asyncio", "select", "signal", "serial",
    "ctypes", "shutil", "tempfile", "importlib", "builtins",
}  # fmt: skip
FORBIDDEN_CALLS = {"open", "print", "input", "exec", "eval", "compile", "__import__"}
# Outside the core, allowed only for type hints under `if TYPE_CHECKING:`.
TYPE_ONLY = {"firmware.calibration"}


def _type_checking_lines(tree: ast.Module) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) in (
            "TYPE_CHECKING",
            "typing.TYPE_CHECKING",
        ):
            for sub in node.body:
                for n in ast.walk(sub):
                    if hasattr(n, "lineno"):
                        lines.add(n.lineno)
    return lines


def impurities(source: str, name: str) -> list[str]:
    """Problems in one module's source: forbidden imports and calls."""
    tree = ast.parse(source)
    type_only = _type_checking_lines(tree)
    core = {f"firmware.{m}" for m in CORE_MODULES}
    found = []
    for node in ast.walk(tree):
        mods: list[str] = []
        if isinstance(node, ast.Import):
            mods = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = "firmware." + base if base else "firmware"
            mods = [base] if base != "firmware" else [f"firmware.{a.name}" for a in node.names]
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            if node.func.id in FORBIDDEN_CALLS:
                found.append(f"{name}:{node.lineno}: calls {node.func.id}()")
        for m in mods:
            root = m.split(".")[0]
            if root in FORBIDDEN:
                found.append(f"{name}:{node.lineno}: imports {m}")
            elif root == "firmware" and m not in core:
                if not (m in TYPE_ONLY and node.lineno in type_only):
                    found.append(f"{name}:{node.lineno}: imports non-core {m}")
    return found


@pytest.mark.parametrize("module", CORE_MODULES)
def test_core_module_is_pure(module: str) -> None:
    path = FIRMWARE / f"{module}.py"
    assert path.is_file(), f"core module {path} missing: update CORE_MODULES"
    assert impurities(path.read_text(), module) == []


def test_every_firmware_module_importing_the_core_is_listed() -> None:
    # A new module that step could call must be checked too: every firmware module that
    # is imported by a core module must itself be in CORE_MODULES (or type-only).
    for module in CORE_MODULES:
        tree = ast.parse((FIRMWARE / f"{module}.py").read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("firmware."):
                sub = node.module.split(".", 1)[1]  # type: ignore[union-attr]
                assert sub in CORE_MODULES or f"firmware.{sub}" in TYPE_ONLY, sub


@pytest.mark.parametrize(
    "src",
    [
        "import time",
        "from time import perf_counter",
        "import numpy as np",
        "from can import Bus",
        "import plant_sim.encoder",
        "import os.path",
        "from firmware.calibration import load_calibration",
        "from . import calibration",
        "x = open('f')",
        "print(1)",
    ],
)
def test_checker_catches_impurity(src: str) -> None:
    assert impurities(src, "sample") != []


def test_checker_allows_type_only_import() -> None:
    src = (
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n"
        "    from firmware.calibration import Calibration\n"
    )
    assert impurities(src, "sample") == []
