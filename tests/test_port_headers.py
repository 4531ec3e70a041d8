"""The C port's headers against the Python core, and the calibration header emitter.

- every fault bit and every constant the C files restate (wsp_faults.h, the bogie
  states, saturation limits, widths) has the value of its Python owner;
- every C record has exactly the fields of its Python twin, and the check that says so
  fails when a field is missing on either side;
- `python -m firmware.calibration --emit-c` on a non-default calibration gives a header
  that, compiled into a C program with wsp_core_init, holds exactly the constants
  Python's core.init derives; bad input is one `error:` line.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from port_build import ROOT, ensure_port_built

from firmware import (
    adaptive,
    core,
    faults,
    fixed,
    safety,
    slide_logic,
    state,
    tick_end,
    wheel_speed,
)
from firmware.c_core import check_records
from firmware.calibration import MAX_BANDS, load_calibration
from firmware.calibration_c import (
    CONSTS_STRUCT,
    PortError,
    c_struct,
    check_names,
)
from firmware.core import init
from firmware.state import CoreState

C_DIR = ROOT / "firmware" / "c"


def _defines(*headers: str) -> dict[str, int]:
    out: dict[str, int] = {}
    for h in headers:
        for m in re.finditer(
            r"^#define\s+(WSP_\w+)\s+(0x[0-9a-fA-F]+|\d+)u?\b", (C_DIR / h).read_text(), re.M
        ):
            out[m.group(1)] = int(m.group(2), 0)
    return out


def test_fault_bits_are_those_of_firmware_faults() -> None:
    d = _defines("wsp_faults.h", "wsp_core.h")
    py = {k: v for k, v in vars(faults).items() if k.isupper() and isinstance(v, int)}
    assert py, "firmware.faults has no constants?"
    for name, value in py.items():
        assert d.get(f"WSP_{name}") == value, (
            f"WSP_{name}: C {d.get(f'WSP_{name}')}, Python {value}"
        )


def test_restated_constants_equal_their_python_owners() -> None:
    d = _defines(
        "wsp_core.h",
        "wsp_fixed.h",
        "wsp_slide_logic.h",
        "wsp_safety.h",
        "wsp_wheel_speed.h",
        "wsp_adaptive.h",
        "wsp_tick_end.h",
    )
    want = {
        "WSP_N_WHEELSETS": state.N_WHEELSETS,
        "WSP_N_BOGIES": state.N_BOGIES,
        "WSP_N_FAULT_BITS": state.N_FAULT_BITS,
        "WSP_MAX_BANDS": MAX_BANDS,
        "WSP_COUNT_BITS": fixed.COUNT_BITS,
        "WSP_COUNT_MASK": fixed.COUNT_MASK,
        "WSP_CLOCK_BITS": fixed.CLOCK_BITS,
        "WSP_CLOCK_MOD": fixed.CLOCK_MOD,
        "WSP_CLOCK_MASK": fixed.CLOCK_MASK,
        "WSP_Q16_SHIFT": fixed.Q16_SHIFT,
        "WSP_Q16_ONE": fixed.Q16_ONE,
        "WSP_BOGIE_OFF": slide_logic.BOGIE_OFF,
        "WSP_BOGIE_FILL": slide_logic.BOGIE_FILL,
        "WSP_BOGIE_HOLD": slide_logic.BOGIE_HOLD,
        "WSP_BOGIE_RELEASE": slide_logic.BOGIE_RELEASE,
        "WSP_RUN_MAX": safety.RUN_MAX,
        "WSP_AGE_MAX": wheel_speed.AGE_MAX,
        "WSP_FAULT_COUNT_MAX": tick_end.FAULT_COUNT_MAX,
        "WSP_WHEEL_FACTOR_SHIFT": fixed.WHEEL_FACTOR_SHIFT,
        "WSP_WHEEL_FACTOR_ONE": fixed.WHEEL_FACTOR_ONE,
        "WSP_ACCEL_FILTER_SHIFT": fixed.ACCEL_FILTER_SHIFT,
        "WSP_ACCEL_FILTER_GAIN": fixed.ACCEL_FILTER_GAIN,
        "WSP_MODE_PAPER": core.MODE_PAPER,
        "WSP_MODE_ADAPTIVE": core.MODE_ADAPTIVE,
        "WSP_PRESS_SEGS": fixed.PRESS_SEGS,
        "WSP_PRESS_POINTS": state.PRESS_POINTS,
        "WSP_PRESS_TABLE": state.PRESS_TABLE,
        "WSP_AD_RUN_MAX": adaptive.RUN_MAX,
        "WSP_AD_STEP_MAX": adaptive.STEP_MAX,
        "WSP_AD_FAR": adaptive.FAR,
        "WSP_AD_TRUST_TICKS": adaptive.TRUST_TICKS,
    }
    for name, value in want.items():
        assert d.get(name) == value, f"{name}: C {d.get(name)}, Python {value}"


def test_c_records_have_the_python_records_fields() -> None:
    check_records()


def test_the_record_check_fails_on_a_missing_or_extra_field(tmp_path: Path) -> None:
    text = (C_DIR / "wsp_core.h").read_text()
    header = tmp_path / "wsp_core.h"
    header.write_text(text.replace("    int32_t jump_max;\n", ""))
    with pytest.raises(PortError, match=r"missing in C \['jump_max'\]"):
        check_names(CONSTS_STRUCT, CoreState.__slots__, c_struct(CONSTS_STRUCT, header))
    with pytest.raises(PortError, match=r"missing in C \['a_new_constant'\]"):
        check_names(
            CONSTS_STRUCT, (*CoreState.__slots__, "a_new_constant"), c_struct(CONSTS_STRUCT)
        )
    header.write_text(
        text.replace("    int32_t jump_max;\n", "    int32_t jump_max;\n    int32_t extra;\n")
    )
    with pytest.raises(PortError, match=r"not in Python \['extra'\]"):
        check_names(CONSTS_STRUCT, CoreState.__slots__, c_struct(CONSTS_STRUCT, header))


CUSTOM_TOML = """
[encoder]
pulses_per_rev = 80
wheel_radius_m = [0.46, 0.455, 0.45, 0.4, 0.44, 0.47]
[timing]
tick_period_s = 0.05
[estimator]
a_min_mps2 = -2.25
reference_rank = 1
[logic]
cutoff_speed_kmh = 4.0
band_lower_kmh = [0.0, 20.0, 60.0]
creep_threshold_pct = [4.0, 2.0, 1.1]
[safety]
safety_timer_s = 6.0
wheel_accel_max_mps2 = 50.0
zero_speed_kmh = 2.0
zero_time_s = 1.5
no_recovery_time_s = 0.8
"""

PRINT_C = """
#include <stdio.h>
#include "wsp_calibration.h"
static wsp_core_state_t st;
int main(void) {
    static const wsp_core_consts_t cal = WSP_CALIBRATION_CONSTS;
    wsp_core_init(&st, &cal);
%s
    return 0;
}
"""


def _print_program() -> str:
    lines = []
    for f in c_struct(CONSTS_STRUCT):
        if f.length:
            for i in range(f.length):
                lines.append(f'    printf("{f.name}[{i}]=%lld\\n", (long long)st.c.{f.name}[{i}]);')
        else:
            lines.append(f'    printf("{f.name}=%lld\\n", (long long)st.c.{f.name});')
    return PRINT_C % "\n".join(lines)


@pytest.mark.parametrize("debug", [False, True])
def test_emitted_header_holds_the_constants_of_python_init(tmp_path: Path, debug: bool) -> None:
    cal_file = tmp_path / "custom.toml"
    cal_file.write_text(CUSTOM_TOML)
    header = tmp_path / "wsp_calibration.h"
    cmd = [
        sys.executable,
        "-m",
        "firmware.calibration",
        "--emit-c",
        str(header),
        "--calibration",
        str(cal_file),
    ]
    r = subprocess.run(
        cmd + (["--debug"] if debug else []), cwd=ROOT, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    src = tmp_path / "print_consts.c"
    src.write_text(_print_program())
    exe = tmp_path / "print_consts"
    cc = [
        "gcc",
        "-std=c99",
        "-Wall",
        "-Wextra",
        "-Wconversion",
        "-Werror",
        f"-I{C_DIR}",
        f"-I{tmp_path}",
    ]
    srcs = subprocess.run(
        ["make", "-s", "port-core-srcs"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    cc += [str(src), *(str(ROOT / p) for p in srcs)]
    r = subprocess.run([*cc, "-o", str(exe)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    got = dict(
        ln.split("=")
        for ln in subprocess.run(
            [str(exe)], capture_output=True, text=True, check=True
        ).stdout.split()
    )
    st = init(load_calibration(cal_file), debug=debug)
    # Independent of the emitter: three values worked out by hand from CUSTOM_TOML.
    assert st.tick_us == 50_000 and st.amin_dt == round(-2.25 * 0.05 * 65536) and st.n_bands == 3
    for f in c_struct(CONSTS_STRUCT):
        value = getattr(st, f.name)
        if f.length:
            padded = [int(x) for x in value] + [0] * (f.length - len(value))
            for i in range(f.length):
                assert int(got[f"{f.name}[{i}]"]) == padded[i], f"{f.name}[{i}]"
        else:
            assert int(got[f.name]) == int(value), f.name
    assert int(got["k_pulse[3]"]) == round(2 * 3.141592653589793 * 0.4 / 80 * 1e6 * 65536)


def test_emitter_bad_calibration_is_one_error_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(CUSTOM_TOML.replace("pulses_per_rev = 80", "pulses_per_rev = 0"))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "firmware.calibration",
            "--emit-c",
            str(tmp_path / "x.h"),
            "--calibration",
            str(bad),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert (
        len(lines) == 1 and lines[0].startswith("error: ") and "encoder.pulses_per_rev" in lines[0]
    )
    assert not (tmp_path / "x.h").exists()


def _one_error_line(argv: list[str]) -> str:
    r = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, check=False)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    return lines[0]


def test_generators_name_the_file_they_cannot_write_or_read(tmp_path: Path) -> None:
    """Every header generator's command: one line naming the file and why."""
    blocker = tmp_path / "a-file"
    blocker.write_text("")  # a folder cannot be made inside a plain file
    target = blocker / "x.h"
    line = _one_error_line([sys.executable, "-m", "firmware.calibration", "--emit-c", str(target)])
    assert line.startswith(f"error: {target}: cannot be written (")
    line = _one_error_line([sys.executable, "-m", "firmware.board_c", str(blocker / "inc")])
    assert line.startswith(f"error: {blocker / 'inc'}: cannot be written (")
    missing = tmp_path / "no-such-vectors.txt"
    tool = str(ROOT / "tools" / "port_vector_cals.py")
    line = _one_error_line([sys.executable, tool, str(tmp_path / "cals.c"), str(missing)])
    assert line.startswith(f"error: {missing}: ") and "cannot be written" not in line


def test_the_core_needs_nothing_but_string_h_and_integer_division() -> None:
    """The Cortex-M4 core library defines every wsp_ symbol it uses and calls nothing
    outside itself but memcpy/memset and libgcc's 64-bit division: no float helpers
    (__aeabi_f*/d*), no malloc, no stdio. Its sources include only the allowed headers."""
    ensure_port_built()
    lib = ROOT / "build" / "port" / "m4" / "libwsp_core.a"
    nm = subprocess.run(["arm-none-eabi-nm", str(lib)], capture_output=True, text=True, check=True)
    defined = {
        ln.split()[-1] for ln in nm.stdout.splitlines() if re.match(r"^[0-9a-f]+ [TtDdBbR]", ln)
    }
    undefined = {ln.split()[-1] for ln in nm.stdout.splitlines() if ln.strip().startswith("U ")}
    assert undefined - defined <= {"memcpy", "memset", "__aeabi_ldivmod"}, undefined - defined
    srcs = subprocess.run(
        ["make", "-s", "port-core-srcs"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    assert len(srcs) >= 7
    for src in srcs:
        for path in (ROOT / src, (ROOT / src).with_suffix(".h")):
            text = re.sub(r"/\*.*?\*/|//[^\n]*", "", path.read_text(), flags=re.DOTALL)
            system = set(re.findall(r"#include <([^>]+)>", text))
            assert system <= {"stdint.h", "stddef.h", "string.h"}, (path.name, system)
            assert not re.search(r"\b(float|double|malloc|free)\b", text), path.name
