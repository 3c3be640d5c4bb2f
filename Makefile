# flatuav — the two commands that matter: `make demo` and `make test`.
# Both create .venv and install what they need (Debian packages too, when run as root).

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-$(shell cat pyproject.toml | sha1sum | cut -c1-12)
BENCH_STAMP := $(VENV)/.bench-$(shell cat pyproject.toml | sha1sum | cut -c1-12)
DEBIAN_PACKAGES := gcc-avr avr-libc binutils-avr simavr libsimavr-dev libsimavrparts1 libelf-dev pkg-config chromium chromium-driver xvfb mesa-vulkan-drivers

.PHONY: all test demo demo-px4 bench lint system-deps venv clean firmware bytecode

all: test

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@rm -f $(VENV)/.installed-*
	@touch $@

venv: $(STAMP)

# The editable install runs from these folders; write their bytecode once so no command start
# recompiles them (with PYTHONDONTWRITEBYTECODE=1 set, as here, Python never caches it itself).
SOURCES := flatuav planning hil firmware_bridge logs analysis campaign examples benchmarks
bytecode: $(STAMP)
	@$(PY) -m compileall -q -j 0 $(SOURCES) > /dev/null

system-deps:
	@bash .ci/system-deps $(DEBIAN_PACKAGES)

firmware: system-deps
	$(MAKE) -C firmware_bridge/firmware

lint: $(STAMP)
	$(VENV)/bin/ruff check .

# Two pytest runs at once (see tests/conftest.py): the wall-clock tests (real PX4, MAVSDK flights,
# simavr, signals, the demo) at normal priority, and the CPU-bound rest under SCHED_IDLE (chrt
# --idle, at nice 19 too) on the CPU they leave idle, so that load cannot skew their timing. The
# second run's output follows.
TEST_LOG := $(VENV)/test-not-realtime.log
test: system-deps $(STAMP) bytecode
	$(VENV)/bin/ruff check .
	@chrt --idle 0 nice -n 19 $(PY) -m pytest -m "not realtime" -p no:cacheprovider > $(TEST_LOG) 2>&1 & rest=$$!; \
	echo "make test: the tests that are not realtime run alongside on idle CPU (output: $(TEST_LOG))"; \
	$(PY) -m pytest -m realtime; realtime=$$?; \
	wait $$rest; others=$$?; \
	echo "==== the tests that are not realtime (run alongside on idle CPU) ===="; cat $(TEST_LOG); \
	echo "make test: realtime tests exit $$realtime, the others exit $$others"; \
	test $$realtime -eq 0 && test $$others -eq 0

demo: system-deps $(STAMP) bytecode
	$(VENV)/bin/flatuav demo --out demo-out

# PX4 = a px4_sitl_default build folder or a PX4-Autopilot tree (default: the shared build).
PX4 ?= $(wildcard ../shared/px4/px4_sitl_default)
demo-px4: system-deps $(STAMP) bytecode
	@test -n "$(PX4)" || { echo "error: no PX4 build found: make demo-px4 PX4=PATH (a px4_sitl_default folder or a PX4-Autopilot tree)" >&2; exit 2; }
	$(VENV)/bin/flatuav demo --out demo-out --px4 $(PX4)

$(BENCH_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,bench]'
	@rm -f $(VENV)/.bench-*
	@touch $@

bench: system-deps $(BENCH_STAMP) bytecode
	$(PY) -m benchmarks.run --write BENCHMARKS.md

clean:
	rm -rf $(VENV) demo-out build *.egg-info
