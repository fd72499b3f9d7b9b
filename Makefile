# it3gen: `make demo` runs the main job, `make test` the whole suite, `make test-fast`
# the suite without its slow and emulator tests (the inner loop, about three minutes).
# All start with `make setup`, which is idempotent: it installs the Debian
# packages that are missing and creates .venv/ with the project in it.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
IT3GEN := $(VENV)/bin/it3gen
DEB_PACKAGES := gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm qemu-system-misc \
                simavr libsimavr-dev gcc-avr avr-libc
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
OUT ?= out

.PHONY: setup debian-packages demo test test-fast clean

setup: debian-packages $(VENV)/.installed

debian-packages:
	@missing=""; \
	for p in $(DEB_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	$(PYTHON) -c 'import venv, ensurepip' 2>/dev/null || missing="$$missing python3-venv"; \
	if [ -n "$$missing" ]; then \
	  echo "setup: installing Debian packages:$$missing"; \
	  $(SUDO) apt-get update -q && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -q --no-install-recommends $$missing; \
	fi

$(VENV)/.installed: pyproject.toml
	@[ -x $(PY) ] || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@touch $@

# The main job on the emulated STM32F1: design, float simulation, generated C
# checked on the host, firmware built and run hardware-in-the-loop in QEMU,
# step cost on the MCU. --force: $(OUT)/demo is this Makefile's (make clean
# removes it), and a directory an it3gen before the .it3gen marker wrote is
# reused; --force never deletes a file it3gen did not write.
DEMO_CONFIG ?= examples/flexible_joint.toml
DEMO_TARGET ?= qemu-stm32f1
DEMO_T ?= 5

demo: setup
	$(IT3GEN) check $(DEMO_CONFIG)
	$(IT3GEN) simulate $(DEMO_CONFIG) --out $(OUT)/demo/simulate --force
	$(IT3GEN) verify $(DEMO_CONFIG) --duration $(DEMO_T) --out $(OUT)/demo/verify --force
	$(IT3GEN) hil $(DEMO_CONFIG) --target $(DEMO_TARGET) --duration $(DEMO_T) --out $(OUT)/demo/hil --force
	$(IT3GEN) bench $(DEMO_CONFIG) --target stm32f1 --out $(OUT)/demo/bench --force --quiet
	$(IT3GEN) robot-sim examples/patrol_robot.toml --duration $(DEMO_T) --out $(OUT)/demo/robot-sim --force
	$(IT3GEN) robot-sim examples/patrol_robot_radio.toml --duration $(DEMO_T) --radio-loss 0.3 --command param-read \
	  --out $(OUT)/demo/robot-radio --force
	@echo "demo: reports and plots in $(OUT)/demo/{simulate,verify,hil,bench,robot-sim,robot-radio}/"

test: setup
	$(PY) -m pytest -q

test-fast: setup
	$(PY) -m pytest -q -m "not slow and not emulator"

clean:
	rm -rf $(OUT) build dist .pytest_cache .hypothesis
