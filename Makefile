# `make run` and `make test` each do the whole set-up on a fresh machine: create .venv when missing,
# install the pinned requirements and the six packages (editable), then run.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PACKAGES := harpy_msgs_py harpy_sim_node harpy_cp_planner harpy_leg_control harpy_driver_template harpy_control harpy_bringup
STAMP := $(VENV)/.installed
SETUP_FILES := requirements.txt $(foreach p,$(PACKAGES),src/$(p)/setup.py src/$(p)/setup.cfg src/$(p)/package.xml)

.PHONY: venv run test bench bench-all clean

venv: $(STAMP)

$(STAMP): $(SETUP_FILES)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation \
		$(foreach p,$(PACKAGES),-e src/$(p))
	# Compile the cores' numba kernels into their disk cache now, not at the first node start-up.
	$(BIN)/python -c 'import harpy_leg_control.estimator, harpy_leg_control.leg_control'
	touch $(STAMP)

run: venv
	rm -rf runs/latest
	$(BIN)/harpy run --duration 20 --record runs/latest
	$(BIN)/harpy bag plot runs/latest -o runs/latest/plots
	$(BIN)/harpy bag render runs/latest -o runs/latest/plots/run.gif

# The tests the wall clock does not judge run on TEST_WORKERS processes (pytest-xdist, a test module
# per worker, so its fixtures run once); then the `serial` ones (real-time pacing, rates, latency,
# the graph as processes) one at a time with the machine to themselves. `pytest` alone runs all in
# one process.
TEST_WORKERS ?= 2

test: venv
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadscope -m 'not serial'
	$(BIN)/python -m pytest -m serial

bench: venv
	$(BIN)/python bench/bench.py

bench-all: venv
	for script in bench/*.py; do $(BIN)/python $$script || exit 1; done

clean:
	rm -rf $(VENV) build install log runs .pytest_cache
