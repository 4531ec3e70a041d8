"""A firmware build that fails is one line naming the make target and make's reason."""

from __future__ import annotations

import pytest

from hil.firmwares import ROOT, FirmwareError, make_target


def test_a_target_make_cannot_build_is_one_line_with_makes_reason() -> None:
    target = ROOT / "build" / "no-such-firmware" / "image.elf"
    with pytest.raises(FirmwareError) as err:
        make_target(target, "the test firmware", "make")
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith("the test firmware could not be built (make build/no-such-firmware/")
    assert "No rule to make target" in text  # make's own last line
    assert not target.exists()


def test_no_make_on_the_path_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(FirmwareError, match=r"no `make` on this machine; install it \(apt-get"):
        make_target(ROOT / "build" / "x.elf", "the test firmware", "make gcc")
