# All set-up is done by these targets themselves: `make demo`, `make test`.
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv demo test lint typecheck pytest bench bench-hil vcan clean faults soak

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VPY) -m hil.demo

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

typecheck: $(STAMP)
	$(VENV)/bin/mypy firmware plant_sim can_dbc hil

pytest: $(STAMP)
	$(VPY) -m pytest -q

# port-test first: pytest's tests/test_port_*.py load what it built.
test: lint typecheck port-test pytest

# Speed and memory figures (never in the tests). bench-hil boots the UML guest.
bench: $(STAMP)
	$(VPY) bench/bench_plant.py
	$(VPY) bench/bench_core.py
	$(VPY) bench/bench_closed_loop.py
	$(VPY) bench/bench_codec.py
	$(VPY) bench/bench_replay.py
	$(VPY) bench/bench_play.py

bench-hil: $(STAMP)
	$(VPY) bench/bench_hil.py

clean:
	rm -rf $(VENV) build *.egg-info out

include firmware/c/port.mk

# Set up vcan0 on a Linux host whose kernel has the vcan module.
vcan:
	@if [ "$$(id -u)" = 0 ]; then S=; else S=sudo; fi; \
	$$S modprobe vcan && \
	( ip link show vcan0 >/dev/null 2>&1 || $$S ip link add dev vcan0 type vcan ) && \
	$$S ip link set up vcan0 && ip -details link show vcan0

# The full fault-injection matrix (hil/campaign.py) over HIL in one UML guest (or the
# host's vcan0 + vcan1 with FAULTS_UML=): table in out/faults/faults.md and .json.
FAULTS_UML ?= --uml
faults: $(STAMP)
	$(VENV)/bin/wsp faults --out out/faults $(FAULTS_UML)

# 24 h of simulated lockstep HIL (864 000 ticks) through repeated braking runs; RSS of
# both processes in out/soak/. Not part of `make test`. SOAK_HOURS=0.05 for a quick check.
SOAK_HOURS ?= 24
soak: $(STAMP)
	$(VPY) bench/bench_soak.py --hours $(SOAK_HOURS)
