"""step is allocation-free and integer-only: shown at run time and in the source.

1. Run time: ``sys.getallocatedblocks()`` shows no net growth over 100 000 steps after
   warm-up (a per-step leak of one object would show 100 000 blocks).
2. Source: the AST of ``step`` and of every function it calls (transitively, resolved
   through each function's module globals, within firmware) contains no container or
   object construction, no call that is not to such a firmware function, no float
   literal and no true division.  ``for`` loops are refused too (an iterator is an
   object): the core loops with ``while``.
"""

from __future__ import annotations

import ast
import builtins
import gc
import inspect
import sys
import textwrap
import types
from collections.abc import Callable
from typing import Any

import pytest

from firmware import core
from firmware.calibration import load_calibration
from firmware.core import CoreInputs, CoreOutputs, init, step

BANNED_NODES: dict[type, str] = {
    ast.List: "list display",
    ast.Tuple: "tuple display",
    ast.Dict: "dict display",
    ast.Set: "set display",
    ast.ListComp: "list comprehension",
    ast.SetComp: "set comprehension",
    ast.DictComp: "dict comprehension",
    ast.GeneratorExp: "generator expression",
    ast.JoinedStr: "f-string",
    ast.Lambda: "lambda",
    ast.Slice: "slice",
    ast.Starred: "starred expression",
    ast.For: "for loop (iterator object)",
    ast.With: "with block",
    ast.Try: "try block",
    ast.Raise: "raise (exception object)",
    ast.Yield: "yield",
    ast.Await: "await",
    ast.FunctionDef: "nested function",
}


def _resolve(node: ast.expr, env: dict[str, Any]) -> Any:
    if isinstance(node, ast.Name):
        if node.id in env:
            return env[node.id]
        return getattr(builtins, node.id, None)
    if isinstance(node, ast.Attribute):
        base = _resolve(node.value, env)
        if isinstance(base, types.ModuleType):
            return getattr(base, node.attr, None)
    return None


def audit(fn: Callable[..., Any], seen: dict[str, list[str]] | None = None) -> dict[str, list[str]]:
    """Map qualified name -> problems, for fn and every firmware function it calls."""
    seen = {} if seen is None else seen
    name = f"{fn.__module__}.{fn.__qualname__}"
    if name in seen:
        return seen
    problems: list[str] = []
    seen[name] = problems
    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    body = tree.body[0]
    assert isinstance(body, ast.FunctionDef)
    callees = []
    for stmt in body.body:
        for node in ast.walk(stmt):
            for kind, what in BANNED_NODES.items():
                if isinstance(node, kind):
                    problems.append(f"line {node.lineno}: {what}")
            if isinstance(node, ast.Constant) and isinstance(node.value, float):
                problems.append(f"line {node.lineno}: float literal")
            if isinstance(node, ast.BinOp | ast.AugAssign) and isinstance(node.op, ast.Div):
                problems.append(f"line {node.lineno}: true division")
            if isinstance(node, ast.Call):
                target = _resolve(node.func, fn.__globals__)
                if isinstance(target, types.FunctionType) and (target.__module__ or "").startswith(
                    "firmware."
                ):
                    callees.append(target)
                else:
                    problems.append(f"line {node.lineno}: call to {ast.unparse(node.func)}")
    for callee in callees:
        audit(callee, seen)
    return seen


def test_step_and_callees_build_nothing() -> None:
    report = audit(core.step)
    # The walk must actually reach the helpers, or it proves nothing.
    for expected in (
        "firmware.wheel_speed.update_wheel",
        "firmware.wheel_speed.drop_reading",
        "firmware.estimator.estimate",
        "firmware.estimator.extrapolate",
        "firmware.slide_logic.creep_q16",
        "firmware.slide_logic.threshold_q16",
        "firmware.slide_logic.bogie_decision",
        "firmware.fixed.sat32",
        "firmware.fixed.div_trunc",
        "firmware.fixed.delta_clock",
        "firmware.fixed.violations_i32",
        "firmware.fixed.violations_i64",
    ):
        assert expected in report, expected
    assert {k: v for k, v in report.items() if v} == {}


def _bad(st: Any, x: int) -> int:
    a = [x]
    b = (x, x)
    c = {x: 1}
    d = {x}
    e = [i for i in range(x)]
    f = f"{x}"
    g = 0.5
    h = x / 2
    for _ in a:
        pass
    k = helper_obj()
    return len(a) + len(b) + len(c) + len(d) + len(e) + len(f) + int(g + h) + k


def helper_obj() -> int:
    return object().__hash__()


def test_audit_catches_constructions() -> None:
    problems = audit(_bad)[f"{__name__}._bad"]
    text = " | ".join(problems)
    for what in (
        "list display",
        "tuple display",
        "dict display",
        "set display",
        "list comprehension",
        "f-string",
        "float literal",
        "true division",
        "for loop",
        "call to len",
        "call to range",
    ):
        assert what in text, what
    # helper_obj is outside firmware, so calling it is itself a problem.
    assert "call to helper_obj" in text


def _slide_tables() -> tuple[list[int], list[int]]:
    """Wheelset 4's slide in a 200-tick cycle: 90 pulses/tick, down by 15 per tick from
    tick 150 (4.3 m/s per tick, a plausible deceleration), 10 ticks locked (1 s, shorter
    than zero_time_s), back up by 15 per tick.  Returns cumulative pulses and the tick of
    the latest edge at each tick of the cycle."""
    rate = [90] * 200
    for i in range(6):
        rate[150 + i] = 75 - 15 * i
        rate[166 + i] = 15 * (i + 1)
    for i in range(156, 166):
        rate[i] = 0
    cum, last, n, e = [], [], 0, 0
    for i in range(200):
        n += rate[i]
        if rate[i]:
            e = i
        cum.append(n)
        last.append(e)
    return cum, last


SLIDE_CUM, SLIDE_EDGE = _slide_tables()


def _fill(inp: CoreInputs, k: int) -> None:
    """Integer encoder model: 90 pulses per tick (26 m/s; the wheelsets agree, or every
    bogie would release and the safety timer inhibit it), count and clock wraps, a slide,
    invalid readings."""
    j = 0
    while j < 6:
        n = 90 * k
        edge = 100_000 * k + 97_000
        if j == 3:  # wheelset 4 slides 22 ticks in 200, 10 of them locked
            c = k % 200
            n = ((k - c) // 200) * SLIDE_CUM[199] + SLIDE_CUM[c]
            edge = 100_000 * (k - c + SLIDE_EDGE[c]) + 97_000
        inp.pulse_count[j] = (n + 1000 * j) & 0xFFF
        inp.edge_time_us[j] = (edge + 123_457 * j) & 0xFFFFF
        inp.sample_time_us[j] = (100_000 * k + 99_000 + 123_457 * j) & 0xFFFFF
        inp.valid[j] = 0 if (j == 1 and k % 37 == 0) else 1
        j += 1


@pytest.mark.parametrize("debug", [True, False])
def test_no_net_allocation_over_100000_steps(debug: bool) -> None:
    from dataclasses import replace

    # wheelset 4's slides (2.2 s above the threshold beside a rolling partner) would be
    # judged an encoder fault after 1 s and end the releases; 3 s keeps them coming
    st = init(replace(load_calibration(), no_recovery_time_s=3.0), debug=debug)
    inp, out = CoreInputs(), CoreOutputs()
    k = 0
    while k < 2000:  # warm-up: every path taken, int caches settled
        _fill(inp, k)
        step(st, inp, out)
        k += 1
    released = 0
    gc.collect()
    gc.disable()
    try:
        before = sys.getallocatedblocks()
        while k < 102_000:
            _fill(inp, k)
            step(st, inp, out)
            released += out.nc_cmd[1]
            k += 1
        after = sys.getallocatedblocks()
    finally:
        gc.enable()
    assert released > 1000  # the slide did drive releases: the release path was measured
    assert after - before <= 4, f"{after - before} blocks more after 100 000 steps"
    assert st.width_violations == 0
