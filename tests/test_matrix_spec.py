"""Matrix files: axes and their spelling, blocks and the cross product, case ids,
sampling, the shipped matrices, and bad files ending in one `error:` line."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import pytest

from hil.cli import main as wsp_main
from hil.matrix.axes import AXES, AXIS_NAMES
from hil.matrix.cases import Case, expand, sample
from hil.matrix.errors import MatrixError
from hil.matrix.spec import MATRIX_DIR, load_matrix

ROOT = Path(__file__).resolve().parent.parent


def _write(tmp_path: Path, text: str, name: str = "m.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_block_is_the_cross_product_of_its_axes(tmp_path: Path) -> None:
    path = _write(
        tmp_path,
        """
[defaults]
load = "empty"
[[block]]
speed_kmh = [30, 60.0]
adhesion = ["dry", "drop@200", "patch@100+50*0.8"]
""",
    )
    cases = load_matrix(str(path)).all_cases()
    got = {(c.speed_kmh, c.adhesion) for c in cases}
    want = set(itertools.product(["30", "60"], ["dry", "drop@200", "patch@100+50*0.8"]))
    assert got == want
    assert len(cases) == 6
    # every other axis at the file's default or the built-in one
    builtin = {a.name: a.default for a in AXES}
    for c in cases:
        assert c.load == "empty"
        assert c.brake == builtin["brake"] == "emergency:P"
        assert c.valve_latency_s == builtin["valve_latency_s"]


def test_blocks_union_without_repeats(tmp_path: Path) -> None:
    path = _write(
        tmp_path,
        """
[[block]]
speed_kmh = [60, 100]
[[block]]
load = ["empty", "loaded"]
""",
    )
    cases = load_matrix(str(path)).all_cases()
    # (60, loaded), (100, loaded) and (100, empty): the default case is in both blocks
    assert {(c.speed_kmh, c.load) for c in cases} == {
        ("60", "loaded"),
        ("100", "loaded"),
        ("100", "empty"),
    }
    assert len({c.id for c in cases}) == 3


def test_case_ids_do_not_depend_on_order_or_spelling(tmp_path: Path) -> None:
    a = _write(
        tmp_path,
        """
[[block]]
speed_kmh = [30, 100]
load = ["empty", 0.5]
brake = ["emergency", "full_service:G"]
""",
        "a.toml",
    )
    b = _write(
        tmp_path,
        """
[[block]]
brake = ["full_service:G", "emergency:P"]
load = [0.50, "empty"]
speed_kmh = [100.0, 30]
""",
        "b.toml",
    )
    ids_a = [c.id for c in load_matrix(str(a)).all_cases()]
    ids_b = [c.id for c in load_matrix(str(b)).all_cases()]
    assert ids_a == ids_b  # same set, and both in id order
    assert ids_a == sorted(ids_a) and len(set(ids_a)) == 8
    # changing any one axis value changes the id
    base = load_matrix(str(a)).all_cases()[0]
    for name in AXIS_NAMES:
        other = Case(**{**base.values(), name: base.values()[name] + "1"})
        assert other.id != base.id


def test_sample_is_seeded_and_independent_of_order() -> None:
    cases = load_matrix("en15595-like").all_cases()
    shuffled = list(reversed(cases))
    s1 = sample(cases, 20, seed=7)
    assert len(s1) == 20 and len({c.id for c in s1}) == 20
    assert set(s1) <= set(cases)
    assert sample(shuffled, 20, seed=7) == s1
    assert sample(cases, 20, seed=8) != s1
    assert sample(cases, len(cases) + 5, seed=1) == sorted(cases, key=lambda c: c.id)


def test_expand_keeps_each_case_once() -> None:
    block = {a.name: (a.default,) for a in AXES}
    assert len(expand([block, block])) == 1


def test_shipped_matrices_cover_every_axis() -> None:
    for name in ("en15595-like", "smoke", "beyond-programme"):
        spec = load_matrix(name)
        cases = spec.all_cases()
        for axis in AXIS_NAMES:
            if axis == "radius_draw":
                continue  # a repetition, not a condition
            assert len({getattr(c, axis) for c in cases}) >= 2, (name, axis)
        adhesion = {c.adhesion.split("@")[0].split("*")[0] for c in cases}
        assert {"drop", "recovery", "patch", "alternating"} <= adhesion, name
        assert any("*" in c.adhesion for c in cases), name
        assert {c.brake for c in cases} >= ({"emergency:P", "full_service:G"}), name
        assert any(c.load not in ("empty", "loaded") for c in cases), name
    big = load_matrix("en15595-like").all_cases()
    assert {c.brake for c in big} == {"emergency:P", "full_service:P", "full_service:G"}
    assert {c.load for c in big} == {"empty", "0.5", "loaded"}
    assert {"0", "60"} <= {c.brake_start_s for c in big}
    assert 100 <= len(big) * 3 <= 600  # a few hundred runs on off, paper, ideal
    assert len(load_matrix("smoke").all_cases()) <= 15


BAD = [
    ("speed_kmh = [30]\n", "unknown key(s) speed_kmh"),
    ("[[block]]\nspeed = [30]\n", "block[0].speed: unknown axis"),
    ("[[block]]\nspeed_kmh = [30, 200]\n", "block[0].speed_kmh[1]"),
    ("[[block]]\nspeed_kmh = [30, 'fast']\n", "block[0].speed_kmh[1]"),
    ("[[block]]\nload = ['half']\n", "block[0].load[0]"),
    ("[[block]]\nload = [1.5]\n", "block[0].load[0]"),
    ("[[block]]\nadhesion = ['wet']\n", "block[0].adhesion[0]"),
    ("[[block]]\nadhesion = ['patch@100']\n", "block[0].adhesion[0]"),
    ("[[block]]\nadhesion = ['dry*9']\n", "block[0].adhesion[0]"),
    ("[[block]]\nbrake = ['full_service:X']\n", "block[0].brake[0]"),
    ("[[block]]\nvalve_latency_s = [0.015]\n", "block[0].valve_latency_s[0]"),
    ("[[block]]\nradius_draw = [-1]\n", "block[0].radius_draw[0]"),
    ("[[block]]\nradius_spread_pct = [10]\n", "block[0].radius_spread_pct[0]"),
    ("[[block]]\nspeed_kmh = []\n", "block[0].speed_kmh: empty list"),
    ("[[block]]\nspeed_kmh = [30, 30.0]\n", "block[0].speed_kmh: a value is listed twice"),
    ("[defaults]\nbrake_start_s = -1\n[[block]]\n", "defaults.brake_start_s"),
    ("name = 'x'\n", "block: missing"),
    ("[sample]\ncases = 0\nseed = 1\n[[block]]\n", "sample.cases"),
    ("[[block]\n", "not valid TOML"),
]


@pytest.mark.parametrize(("text", "fragment"), BAD)
def test_bad_matrix_file_is_one_error_line(
    tmp_path: Path, capsys, text: str, fragment: str
) -> None:
    path = _write(tmp_path, text, "bad.toml")
    with pytest.raises(MatrixError) as info:
        load_matrix(str(path))
    assert str(path) in str(info.value) and fragment in str(info.value)
    code = wsp_main(["matrix", "--matrix", str(path), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith("error: ") and fragment in err[0]
    assert not (tmp_path / "o").exists()


def test_bad_options_are_one_error_line(tmp_path: Path, capsys) -> None:
    out = str(tmp_path / "o")
    for argv, fragment in (
        (["--matrix", "nonesuch", "--out", out], "no such matrix file"),
        (["--matrix", "smoke", "--out", out, "--controller", "off,wsp2"], "'wsp2' unknown"),
        (["--matrix", "smoke", "--out", out, "--controller", "off:x.toml"], "no calibration"),
        (["--matrix", "smoke", "--out", out, "--controller", "paper:nope.toml"], "nope.toml"),
        (["--matrix", "smoke", "--out", out, "--case", "123456abcdef"], "not a case of smoke"),
        (["--matrix", "smoke", "--out", out, "--workers", "0"], "--workers"),
        (["--matrix", "smoke"], "--out"),
    ):
        assert wsp_main(["matrix", *argv]) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and fragment in err[0], (argv, err)


def test_bad_matrix_file_from_the_command_line_has_no_traceback(tmp_path: Path) -> None:
    path = _write(tmp_path, "[[block]]\nadhesion = ['drop@']\n", "bad.toml")
    res = subprocess.run(
        [sys.executable, "-m", "hil.cli", "matrix", "--matrix", str(path), "--out", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert res.stderr.startswith("error: ") and "block[0].adhesion[0]" in res.stderr


def test_shipped_matrices_are_listed() -> None:
    assert sorted(p.stem for p in MATRIX_DIR.glob("*.toml")) == [
        "beyond-programme",
        "en15595-like",
        "smoke",
    ]


def test_the_beyond_programme_matrix_has_no_case_of_the_default_one() -> None:
    """It checks a logic chosen on the default matrix on conditions it was not chosen
    on: no physical case (hence no case id) in common."""
    default = {c.id for c in load_matrix("en15595-like").all_cases()}
    beyond = load_matrix("beyond-programme").all_cases()
    assert len(beyond) > 100
    assert not default & {c.id for c in beyond}
