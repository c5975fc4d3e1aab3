# carmi: two commands on a fresh machine.
#   make run   creates the environment, installs, runs the paper's scenario suite with every
#              service as its own process, in decider mode map and then in the paper's mode,
#              and writes the report: the paper's tables, map mode beside (folder printed last)
#   make test  installs everything the tests need (Debian packages too) and runs the suite
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
SUDO := $(shell [ "$$(id -u)" -eq 0 ] || echo sudo)
APT_FILES := $(wildcard firmware/apt.txt deploy/apt.txt)
OUT ?= out/paper-suite
TRIALS ?= 5
MAP_TRIALS ?= $(TRIALS)
PORT ?= /dev/carmi-board
include firmware/port-check.mk

.PHONY: run test lint format apt venv firmware systemd flash-arduino flash-micropython clean no-analytics

$(BIN)/.installed: pyproject.toml
	@[ -x $(BIN)/python ] || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --disable-pip-version-check -e '.[test]'
	touch $@

venv: $(BIN)/.installed

# Install the Debian packages the tests need, only those missing.
apt:
	@missing=$$(for p in $$(cat $(APT_FILES) | sort -u); do \
		dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q 'ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
		echo "installing Debian packages: $$missing"; \
		$(SUDO) apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends $$missing; \
	fi

firmware: apt venv
	$(MAKE) -s -f firmware/firmware.mk build host-test harness mpy-check mpy-test

lint: venv
	$(BIN)/ruff check .

# Rerun sends no analytics from this machine (its CLI keeps the switch in the user's config).
no-analytics: venv
	@$(BIN)/rerun analytics disable >/dev/null

test: apt venv firmware lint no-analytics
	$(BIN)/python -m pytest -q -p no:cacheprovider tests

run: venv no-analytics
	$(BIN)/carmi referee suite services/referee/scenarios --processes --decider-mode map \
		--trials $(MAP_TRIALS) --json $(OUT)/map-result.json
	$(BIN)/carmi referee suite services/referee/scenarios --processes --decider-mode paper \
		--trials $(TRIALS) --json $(OUT)/result.json --report $(OUT) \
		--beside map=$(OUT)/map-result.json
	@echo "report: $(abspath $(OUT))/report.md"

systemd: venv
	$(BIN)/python -m services.ops.systemd deploy/systemd

flash-arduino flash-micropython: venv
	$(MAKE) -f firmware/firmware.mk $@ PORT=$(PORT)

format: venv
	$(BIN)/ruff format .

clean:
	rm -rf build out
