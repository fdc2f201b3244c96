# The two set-up commands of README.md: `make demo` (the main job) and `make test`.
# Both create the virtual environment from requirements.txt on first use.
VENV := .venv
PY := $(VENV)/bin/python
MT := $(VENV)/bin/matter-transport
STAMP := $(VENV)/.installed
OUT ?= out
PYTHON ?= python3
# DDS discovery stays on this machine (see README, "Networking").
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: venv demo test bench clean

$(STAMP): requirements.txt setup.py package.xml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps -e . --config-settings editable_mode=compat
# ros2 and ros2 launch are not on PyPI: installed from ../shared/ros-tools where it exists
# (CI's read-only copy beside the clone); elsewhere the tests that need them are skipped
	if [ -d ../shared/ros-tools ]; then ../shared/ros-tools/install $(VENV); fi
	touch $@

venv: $(STAMP)

# Main job: N = 6 on R_g = 0.17 for 20 gait periods in simulation, recorded to a bag,
# then the bac report.
demo: venv
	rm -rf $(OUT)/bag $(OUT)/report
	$(MT) bringup --sim --record $(OUT)/bag --periods 20 --log-dir $(OUT)/logs
	$(MT) analyze $(OUT)/bag --out $(OUT)/report

test: venv
	$(PY) -m pytest

bench: venv
	for b in gait model sim can record analyze experiment; do $(MT) bench $$b || exit 1; done

clean:
	rm -rf $(VENV) $(OUT) build install log
