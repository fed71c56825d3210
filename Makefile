# SwarmCarry: `make demo` runs the main job, `make test` runs every check.
# Both create .venv when it is missing and install requirements.txt into it whenever that
# file changed since the last install.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
PACKAGES := swarm_msgs_py swarm_planner swarm_agent swarm_sim
REQUIREMENTS := $(VENV)/.requirements-installed
# The editable installs are redone when a package's setup.py (its entry points) changes.
STAMP := $(VENV)/.swarmcarry-installed

.PHONY: demo figures test lint colcon clean

$(PY):
	$(PYTHON) -m venv $(VENV)

$(REQUIREMENTS): requirements.txt | $(PY)
	$(PY) -m pip install --quiet -r requirements.txt
	touch $(REQUIREMENTS)

$(STAMP): $(REQUIREMENTS) $(foreach p,$(PACKAGES),$(p)/setup.py $(p)/setup.cfg)
	$(PY) -m pip install --quiet --no-deps $(foreach p,$(PACKAGES),-e $(p))
	touch $(STAMP)

# The main job: the live system on the paper's Fig. 5 (six agents, 20 ground obstacles and a
# hovering sphere): plans, runs every node as its own process, records a bag, writes the
# report and the figures. SCENARIO=fig4 runs the eight-agent switching case.
SCENARIO ?= fig5
SEED ?= 0
demo: $(STAMP)
	$(VENV)/bin/run_scenario --scenario $(SCENARIO) --seed $(SEED) \
		--out runs/$(SCENARIO)-seed$(SEED)-$$(date +%Y%m%d-%H%M%S)

# The paper's Fig. 2-6, each by its own tool, and a table of the paper's numbers beside ours
# (summary.md; a few minutes).
figures: $(STAMP)
	$(VENV)/bin/paper_figures --seed $(SEED) --out runs/figures-seed$(SEED)-$$(date +%Y%m%d-%H%M%S)

# The unit tests on every core (pytest-xdist), then the integration tests one at a time: they
# start node processes that keep wall-clock deadlines, so they get the machine to themselves.
test: $(STAMP) lint
	$(PY) -m pytest tests/unit -n auto
	$(PY) -m pytest tests/integration

lint: $(STAMP)
	$(PY) -m flake8 $(PACKAGES) tests bench
	$(PY) -m pydocstyle $(PACKAGES) tests bench

colcon: $(STAMP)
	cd ros_ws && ../$(VENV)/bin/colcon build --symlink-install

clean:
	rm -rf $(VENV) ros_ws/build ros_ws/install ros_ws/log
