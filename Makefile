# climbgen: one command for the main job, one for the tests (both set themselves up).
#   make run     generate the paper robot's firmware (with loop plots), build it, co-simulate
#                it -> build/
#   make sim     only the co-simulation of the paper's four experiments -> build/sim
#   make test    the whole test suite, on every core (pytest-xdist: TEST_JOBS=auto workers,
#                TEST_JOBS=0 runs it in this process)
#   make test-fast  the inner loop: the suite without tests marked slow or toolchain (<= 60 s)
#   make test-profile  make test with CPU seconds (own + child processes) per test, file and
#                worker: the top 30 and the totals, every record in build/test-profile.json
#   make golden  refresh the committed firmware/ from the generator
#   make bench   measured numbers (timings, sizes, cycles) -> build/bench.json; BENCH=generate,sim_case2
#                runs only those (their keys updated in an existing bench.json)
#   make pil     processor-in-the-loop: the generated C on host, Cortex-M3/M0+ (QEMU) and
#                ATmega328P (simavr), back to back with the bit-exact model
#   make cost    cycles/instructions/flash/RAM on those CPUs -> build/firmware/COST.md
#   make longrun one simulated hour of climbing plus a transit past 2^28 counts -> build/longrun
#   make faultsweep  200 case3 runs with random A, B (+-30 %), friction, payload, every second
#                with a frozen or reversed encoder: false trips, latency -> build/faultsweep
#   make arduino the Arduino library (climbgen --arduino) -> build/arduino/climbgen and
#                build/arduino/climbgen.zip; then every example sketch of it built by
#                arduino-builder (board arduino:avr:uno), with the IDE's flash/RAM report
#                and each sketch's RAM budget (static + deepest stack measured on simavr)
#                (scratch: build/arduino-build)
#   make emulate the AVR image of make avr on an emulated ATmega328P (simavr) against the plant:
#                case2 and case3 (and EMULATE_SCENARIO=FILE) -> build/emulate (docs/emulate.md)
#   make emulate-flash  the same board started from the Uno bootloader, programmed by the
#                generated make flash-avr (avrdude -c arduino) over a pty, then case2 runs
#   make fuzz    libFuzzer (clang, UBSan+ASan) on the control tick and the encoder, FUZZ_TIME s
#                each (-max_total_time, default 60), after 3 x 10^7 sanitized random ticks, on
#                the paper tree and on the same with the power-up check (fault_check = true)
#                -> build/fuzz (corpora kept between runs; crashes land there too)
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)
OUT    ?= build
FUZZ_TIME ?= 60
EMULATE_SCENARIO ?=
BENCH ?=
# pytest-xdist workers of make test / test-fast (auto: one per core; 0: none, one process).
# loadfile: a module runs on one worker (its fixtures are built once); the longest modules are
# handed out first (tests/conftest.py LONGEST_FIRST, kept by --no-loadscope-reorder).
TEST_JOBS ?= auto
PYTEST := $(PY) -m pytest tests -q \
    $(if $(filter 0,$(TEST_JOBS)),,-n $(TEST_JOBS) --dist loadfile --no-loadscope-reorder)

.PHONY: all setup run sim test test-fast test-profile golden docs-keys bench pil cost longrun faultsweep arduino toolchains fuzz emulate emulate-flash clean

all: run

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip setuptools wheel
	rm -rf build/lib build/bdist.*
	$(PY) -m pip install --quiet ".[test]"
	rm -f $(VENV)/.installed-*
	touch $@

# setuptools builds in build/lib and build/bdist.*: removed first, so that files of an older
# layout (the import names before climbgen.*) cannot ship in the wheel
setup: $(STAMP)
	rm -rf build/lib build/bdist.*
	$(PY) -m pip install --quiet --no-deps --no-build-isolation --force-reinstall .

run: setup
	@if command -v avr-gcc >/dev/null && command -v arm-none-eabi-gcc >/dev/null \
	    && command -v qemu-system-arm >/dev/null && [ -f /usr/include/simavr/sim_avr.h ]; then \
	    $(VENV)/bin/climbgen --pole -50 --out "$(OUT)/firmware" --force --measure --plots; \
	else echo "cross toolchains not installed: REPORT.md without sizes and cycle costs"; \
	    $(VENV)/bin/climbgen --pole -50 --out "$(OUT)/firmware" --force --plots; fi
	$(VENV)/bin/climbgen build-check "$(OUT)/firmware" "$(OUT)/objects"
	$(MAKE) -s -C "$(OUT)/firmware" host BUILD=../host
	$(VENV)/bin/climbgen sim --scenario all --out "$(OUT)/sim"
	$(VENV)/bin/climbgen sim --scenario case2 --no-feedforward --out "$(OUT)/sim-no-feedforward"
	@echo 'firmware and REPORT.md (with measured sizes and cycles): $(OUT)/firmware/'
	@echo 'plots, traces and metrics: $(OUT)/sim/ and $(OUT)/sim-no-feedforward/'

sim: setup
	$(VENV)/bin/climbgen sim --scenario all --out "$(OUT)/sim"

test: setup
	$(PYTEST)

test-fast: setup
	$(PYTEST) -m "not slow and not toolchain"

# the suite's CPU budget (tests/cpu_profile.py): what to cut when make test gets slow
test-profile: setup
	$(PYTEST) --cpu-profile --cpu-profile-out "$(OUT)/test-profile.json"

golden: setup
	$(VENV)/bin/climbgen --pole -50 --out firmware --force

# the robot.toml key tables of README.md and docs/faults.md, from codegen/config_keys.py
docs-keys: setup
	$(VENV)/bin/climbgen docs-keys README.md docs/faults.md

bench: setup
	$(VENV)/bin/climbgen bench --out "$(OUT)/bench.json" $(if $(BENCH),--only "$(BENCH)")

pil: setup
	$(VENV)/bin/climbgen --pole -50 --out "$(OUT)/firmware" --force
	$(VENV)/bin/climbgen pil --tree "$(OUT)/firmware" --work "$(OUT)/pil"

cost: setup
	$(VENV)/bin/climbgen --pole -50 --out "$(OUT)/firmware" --force
	$(VENV)/bin/climbgen cost --report "$(OUT)/firmware" --work "$(OUT)/pil-cost"

# The cross toolchains and analysers (Debian; root).  --no-install-recommends keeps it ~1 GB.
toolchains:
	apt-get update -qq
	apt-get install -y -qq --no-install-recommends gcc-arm-none-eabi libnewlib-arm-none-eabi \
	    qemu-system-arm gcc-avr avr-libc simavr libsimavr-dev cppcheck clang libclang-rt-14-dev \
	    avrdude arduino-core-avr arduino-builder cmake ninja-build

longrun: setup
	$(VENV)/bin/climbgen longrun --hours 1 --goal-log2 28 --out "$(OUT)/longrun"

faultsweep: setup
	$(VENV)/bin/climbgen faultsweep --runs 200 --out "$(OUT)/faultsweep"

arduino: setup
	$(VENV)/bin/climbgen --pole -50 --arduino "$(OUT)/arduino/climbgen" \
	    --arduino-zip "$(OUT)/arduino/climbgen.zip" --force
	$(VENV)/bin/climbgen arduino-build "$(OUT)/arduino/climbgen" --work "$(OUT)/arduino-build"
emulate: setup
	$(VENV)/bin/climbgen emulate --scenario case2 --scenario case3 \
	    $(if $(EMULATE_SCENARIO),--scenario "$(EMULATE_SCENARIO)") --out $(OUT)/emulate

emulate-flash: setup
	$(VENV)/bin/climbgen emulate --bootloader --scenario case2 --out $(OUT)/emulate-flash

fuzz: setup
	$(VENV)/bin/climbgen fuzz --out "$(OUT)/fuzz" --time $(FUZZ_TIME)

clean:
	rm -rf "$(OUT)" .pytest_cache
