"""step is allocation-free and integer-only: shown at run time and in the source.

1. Source: the AST of ``step`` and of every function it calls (transitively, resolved
   through each function's module globals, within firmware) contains no container or
   object construction, no call that is not to such a firmware function (so no
   ``list()``, ``dict()``, ``tuple()``, ``str()``, ``len()``...), no sequence arithmetic
   (``+``, ``*``, ``%`` with a list, tuple or string operand: ``[0] * n``, ``a + b``, string
   building), no string constant, no float literal and no true division.  ``for`` loops
   are refused too (an iterator is an object): the core loops with ``while``.  Which
   names are sequences is known from the objects themselves: the attributes of the
   state, inputs and outputs that hold lists, module globals that are sequences,
   parameters annotated as such, and locals bound to any of these.
2. Run time, transient: every bytecode instruction that step and its callees execute
   is traced (``sys.settrace`` with opcode events), with every call into C
   (``sys.setprofile``): no instruction that builds a container, string, slice,
   function or iterator, no call into C, no Python frame outside firmware.  The
   state's, inputs' and outputs' lists are swapped for a list type whose ``+``, ``*``,
   copy and iteration report themselves, so list arithmetic on them is caught as it
   happens, whether or not the result is kept.
3. Run time, net: ``sys.getallocatedblocks()`` shows no growth over 100 000 steps after
   warm-up (a per-step leak of one object would show 100 000 blocks).

What Python cannot avoid: every int outside the small-int cache (-5..256), i.e. most
speeds, times and Q16 products, is a heap object, made by an arithmetic instruction
and freed when the name is rebound; so is the frame of each Python call (on the
interpreter's own stack since 3.11).  The C port has neither: its int32_t/int64_t
values live in registers and on the call stack, as the frames of its calls do, so
these are not allocations it makes.  The checks above therefore let ``BINARY_OP`` on
ints and calls to firmware functions pass, and flag everything that builds a
container or a string.
"""

from __future__ import annotations

import ast
import builtins
import dis
import gc
import inspect
import sys
import textwrap
import types
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from firmware import core
from firmware.calibration import DEFAULT_PATH, PAPER_PATH, load_calibration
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
    ast.AsyncFunctionDef: "nested function",
    ast.ClassDef: "class definition",
    ast.Assert: "assert (exception object)",
}
SEQUENCE_TYPES = (list, tuple, str, bytes, bytearray, dict, set, frozenset)
SEQUENCE_ANNOTATIONS = ("list", "tuple", "str", "bytes", "dict", "set", "Sequence")


def _sequence_attributes() -> frozenset[str]:
    """Attribute names that hold a sequence on the state (from ``init``), the inputs
    and the outputs, and on any firmware object they hold. Their elements are ints
    (checked), so a subscript of one is an int."""
    names: set[str] = set()
    todo: list[Any] = [init(load_calibration(PAPER_PATH)), CoreInputs(), CoreOutputs()]
    seen: set[int] = set()
    while todo:
        obj = todo.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        slots = [s for c in type(obj).__mro__ for s in getattr(c, "__slots__", ())]
        for attr in [*slots, *getattr(obj, "__dict__", {})]:
            value = getattr(obj, attr, None)
            if isinstance(value, SEQUENCE_TYPES):
                names.add(attr)
                if isinstance(value, list | tuple):
                    assert all(type(x) is int for x in value), f"{attr} holds a non-int"
            elif type(value).__module__.startswith("firmware."):
                todo.append(value)
    return frozenset(names)


SEQUENCE_ATTRIBUTES = _sequence_attributes()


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


class _Sequences:
    """Which expressions of one function are sequences (lists, tuples, strings)."""

    def __init__(self, fn: Callable[..., Any], body: ast.FunctionDef) -> None:
        self.env = fn.__globals__
        self.local: set[str] = set()
        for a in [*body.args.posonlyargs, *body.args.args, *body.args.kwonlyargs]:
            text = ast.unparse(a.annotation) if a.annotation is not None else ""
            if any(word in text for word in SEQUENCE_ANNOTATIONS):
                self.local.add(a.arg)
        changed = True
        while changed:  # locals bound to a sequence, to a fixed point
            changed = False
            for node in ast.walk(body):
                targets: list[ast.expr] = []
                if isinstance(node, ast.Assign):
                    targets, value = node.targets, node.value
                elif isinstance(node, ast.AnnAssign | ast.NamedExpr) and node.value is not None:
                    targets, value = [node.target], node.value
                for t in targets:
                    if isinstance(t, ast.Name) and t.id not in self.local and self(value):
                        self.local.add(t.id)
                        changed = True

    def __call__(self, node: ast.expr) -> bool:
        if isinstance(node, ast.Constant):
            return isinstance(node.value, str | bytes)
        if isinstance(node, ast.Name):
            if node.id in self.local:
                return True
            return isinstance(self.env.get(node.id), SEQUENCE_TYPES)
        if isinstance(node, ast.Attribute):
            return node.attr in SEQUENCE_ATTRIBUTES or isinstance(
                _resolve(node, self.env), SEQUENCE_TYPES
            )
        if isinstance(node, ast.BinOp):
            return self(node.left) or self(node.right)
        if isinstance(node, ast.IfExp):
            return self(node.body) or self(node.orelse)
        if isinstance(node, ast.BoolOp):
            return any(self(v) for v in node.values)
        if isinstance(node, ast.Call):
            target = _resolve(node.func, self.env)
            ret = getattr(target, "__annotations__", {}).get("return", "")
            return any(word in str(ret) for word in SEQUENCE_ANNOTATIONS)
        return False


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
    is_seq = _Sequences(fn, body)
    stmts = body.body
    if stmts and isinstance(stmts[0], ast.Expr) and isinstance(stmts[0].value, ast.Constant):
        stmts = stmts[1:]  # the docstring is the function's, not built at run time
    callees = []
    for stmt in stmts:
        for node in ast.walk(stmt):
            for kind, what in BANNED_NODES.items():
                if isinstance(node, kind):
                    problems.append(f"line {node.lineno}: {what}")
            if isinstance(node, ast.Constant) and isinstance(node.value, float):
                problems.append(f"line {node.lineno}: float literal")
            if isinstance(node, ast.Constant) and isinstance(node.value, str | bytes):
                problems.append(f"line {node.lineno}: string constant")
            if isinstance(node, ast.BinOp | ast.AugAssign) and isinstance(node.op, ast.Div):
                problems.append(f"line {node.lineno}: true division")
            if isinstance(node, ast.BinOp) and (is_seq(node.left) or is_seq(node.right)):
                problems.append(f"line {node.lineno}: sequence arithmetic {ast.unparse(node)}")
            if isinstance(node, ast.AugAssign) and (is_seq(node.target) or is_seq(node.value)):
                problems.append(f"line {node.lineno}: sequence arithmetic {ast.unparse(node)}")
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
        "firmware.adaptive.step_adaptive",
        "firmware.tick_start.start_tick",
        "firmware.tick_end.finish",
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
        "firmware.safety.check_wheel",
        "firmware.safety.check_recovery",
        "firmware.safety.bogie_guard",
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


ZEROS = (0, 0, 0)


def _sequence_arithmetic(st: Any, inp: CoreInputs, runs: list[int], j: int) -> int:
    a = st.speed
    both = a + st.ready
    b = st.speed[j] + st.ready[j]
    tripled = runs * 3
    padded = ZEROS + ZEROS
    a += inp.valid
    label = "wheel %d" % j  # noqa: UP031 - the string building the audit must catch
    copied = list(a) + tuple(runs) + dict() + str(j)
    return b + len(both) + len(tripled) + len(padded) + len(label) + len(copied)


def test_audit_catches_sequence_arithmetic_and_builder_calls() -> None:
    problems = audit(_sequence_arithmetic)[f"{__name__}._sequence_arithmetic"]
    text = " | ".join(problems)
    for what in (
        "sequence arithmetic a + st.ready",  # a local alias of a state list
        "sequence arithmetic runs * 3",  # a parameter annotated list[int]
        "sequence arithmetic ZEROS + ZEROS",  # a module tuple
        "sequence arithmetic a += inp.valid",
        "sequence arithmetic 'wheel %d' % j",
        "string constant",
        "call to list",
        "call to tuple",
        "call to dict",
        "call to str",
    ):
        assert what in text, what
    # Subscripts are ints: the element sum on line 3 of the function is not flagged.
    assert not any("st.speed[j] + st.ready[j]" in p for p in problems), problems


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
    invalid readings (in the first 140 ticks of every 400: the slide at tick 200 of them
    comes after more than a safety timer without one, where the adaptive logic's
    pressure bound holds)."""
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
        inp.valid[j] = 0 if (j == 1 and k % 37 == 0 and k % 400 < 140) else 1
        j += 1


LOGICS = {"paper": PAPER_PATH, "adaptive": DEFAULT_PATH}
"""The two logics of the core, by the calibration file that selects each."""


@pytest.mark.parametrize("logic", sorted(LOGICS))
@pytest.mark.parametrize("debug", [True, False])
def test_no_net_allocation_over_100000_steps(debug: bool, logic: str) -> None:
    from dataclasses import replace

    # wheelset 4's slides (2.2 s above the threshold beside a rolling partner) would be
    # judged an encoder fault after 1 s and end the releases; 3 s keeps them coming
    st = init(replace(load_calibration(LOGICS[logic]), no_recovery_time_s=3.0), debug=debug)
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
    # A state field that comes to hold an int outside the small-int cache (a creep
    # target climbing, a timer past 256) keeps one block; a leak per step would show
    # about 100 000.
    assert after - before <= 16, f"{after - before} blocks more after 100 000 steps"
    assert st.width_violations == 0


# --- run time: what one step builds, instruction by instruction ------------------------------

BUILDING_OPCODES = frozenset(
    {
        "BUILD_LIST", "BUILD_TUPLE", "BUILD_MAP", "BUILD_SET", "BUILD_STRING", "BUILD_SLICE",
        "BUILD_CONST_KEY_MAP", "LIST_APPEND", "LIST_EXTEND", "LIST_TO_TUPLE", "SET_ADD",
        "SET_UPDATE", "MAP_ADD", "DICT_MERGE", "DICT_UPDATE", "FORMAT_VALUE", "MAKE_FUNCTION",
        "MAKE_CELL", "GET_ITER", "CALL_FUNCTION_EX", "UNPACK_EX", "RAISE_VARARGS",
        "LOAD_BUILD_CLASS", "BEFORE_WITH", "PUSH_EXC_INFO", "RETURN_GENERATOR", "IMPORT_NAME",
    }
)  # fmt: skip
"""Instructions that make a new container, string, slice, function, cell, iterator or
exception (CPython 3.11+ names; ``KW_NAMES`` keyword calls are calls, already refused)."""
FIRMWARE_DIR = str(Path(core.__file__).resolve().parent)


class GuardList(list):  # type: ignore[type-arg]
    """A list that reports every operation building another sequence from it."""

    reports: list[str] = []

    def _report(self, what: str) -> None:
        frame = sys._getframe(2)
        GuardList.reports.append(f"{frame.f_code.co_name}:{frame.f_lineno}: list {what}")

    def __add__(self, other: Any) -> Any:
        self._report("+")
        return list.__add__(self, other)

    def __radd__(self, other: Any) -> Any:
        self._report("+")
        return list(other) + list(self)

    def __iadd__(self, other: Any) -> Any:
        self._report("+=")
        return list.__iadd__(self, other)

    def __mul__(self, n: Any) -> Any:
        self._report("*")
        return list.__mul__(self, n)

    __rmul__ = __mul__

    def __imul__(self, n: Any) -> Any:
        self._report("*=")
        return list.__imul__(self, n)

    def __iter__(self) -> Iterator[Any]:
        self._report("iteration")
        return list.__iter__(self)

    def copy(self) -> list[Any]:
        self._report("copy")
        return list.copy(self)


def guard_lists(*objects: Any) -> None:
    """Swap every list attribute of these objects (and of the firmware objects they
    hold) for a GuardList with the same items, in place."""
    todo, seen = list(objects), set()
    while todo:
        obj = todo.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        slots = [s for c in type(obj).__mro__ for s in getattr(c, "__slots__", ())]
        for attr in [*slots, *getattr(obj, "__dict__", {})]:
            value = getattr(obj, attr, None)
            if type(value) is list:
                setattr(obj, attr, GuardList(value))
            elif type(value).__module__.startswith("firmware."):
                todo.append(value)


class StepTracer:
    """Every instruction executed in code under ``root``, and every call out of it."""

    def __init__(self, root: str) -> None:
        self.root = root
        self.problems: list[str] = []
        self.entered: set[str] = set()
        self._ops: dict[types.CodeType, dict[int, str]] = {}

    def _ours(self, frame: types.FrameType | None) -> bool:
        return frame is not None and frame.f_code.co_filename.startswith(self.root)

    def trace(self, frame: types.FrameType, event: str, arg: Any) -> Any:
        if event == "call":
            if not self._ours(frame):
                if self._ours(frame.f_back):
                    self.problems.append(f"calls Python outside: {frame.f_code.co_qualname}")
                return None
            self.entered.add(f"{frame.f_globals['__name__']}.{frame.f_code.co_qualname}")
            frame.f_trace_opcodes = True
            return self.trace
        if event == "opcode":
            code = frame.f_code
            ops = self._ops.get(code)
            if ops is None:
                ops = self._ops[code] = {i.offset: i.opname for i in dis.get_instructions(code)}
            op = ops.get(frame.f_lasti, "")
            if op in BUILDING_OPCODES:
                self.problems.append(f"{code.co_qualname}:{frame.f_lineno}: {op}")
        return self.trace

    def profile(self, frame: types.FrameType, event: str, arg: Any) -> None:
        if event == "c_call" and self._ours(frame):
            self.problems.append(
                f"{frame.f_code.co_qualname}:{frame.f_lineno}: calls C {arg.__qualname__}"
            )

    def run(self, fn: Callable[..., Any], *args: Any) -> None:
        sys.settrace(self.trace)
        sys.setprofile(self.profile)
        try:
            fn(*args)
        finally:
            sys.setprofile(None)
            sys.settrace(None)


def _transient(st: Any, j: int) -> int:
    """What the tracer must see: a list made and dropped, list + list on state lists."""
    scratch = [0] * 8
    both = st.speed + st.ready
    return scratch[j] + both[j]


def test_the_tracer_sees_transient_containers() -> None:
    from dataclasses import replace

    st = init(replace(load_calibration(PAPER_PATH)))
    guard_lists(st)
    GuardList.reports.clear()
    tracer = StepTracer(__file__)
    tracer.run(_transient, st, 1)
    assert any("BUILD_LIST" in p for p in tracer.problems), tracer.problems
    assert any("list +" in r for r in GuardList.reports), GuardList.reports


def _crawl(inp: CoreInputs, k: int) -> None:
    """Every wheelset one pulse per tick (about 0.3 m/s): below the cut-off, standstill."""
    j = 0
    while j < 6:
        inp.pulse_count[j] = k & 0xFFF
        inp.edge_time_us[j] = (100_000 * k + 50_000) & 0xFFFFF
        inp.sample_time_us[j] = (100_000 * k + 99_000) & 0xFFFFF
        inp.valid[j] = 1
        j += 1


@pytest.mark.parametrize("debug", [True, False])
def test_a_step_builds_no_container_even_transiently(debug: bool) -> None:
    from dataclasses import replace

    tracer = StepTracer(FIRMWARE_DIR)
    GuardList.reports.clear()
    for logic in sorted(LOGICS):
        cal = replace(load_calibration(LOGICS[logic]), no_recovery_time_s=3.0)
        # A slide cycle of _fill (the release path), then every reading lost (v_est
        # extrapolated), then a fresh board crawling below the cut-off (standstill).
        st = init(cal, debug=debug)
        inp, out = CoreInputs(), CoreOutputs()
        guard_lists(st, inp, out)
        released = 0
        k = 0
        while k < 400:
            _fill(inp, k)
            tracer.run(step, st, inp, out)
            released += out.nc_cmd[1]
            k += 1
        j = 0
        while j < 6:
            inp.valid[j] = 0
            j += 1
        tracer.run(step, st, inp, out)
        st = init(cal, debug=debug)
        guard_lists(st)
        k = 0
        while k < 5:
            _crawl(inp, k)
            tracer.run(step, st, inp, out)
            k += 1
        assert released > 5, logic  # the release path ran under the tracer
    reached = set(audit(core.step))
    if not debug:
        reached -= {"firmware.fixed.violations_i32", "firmware.fixed.violations_i64"}
    assert sorted(reached - tracer.entered) == []  # the trace ran all the audit read
    assert tracer.problems == [] and GuardList.reports == []
