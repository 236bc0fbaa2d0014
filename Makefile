# edge: every target creates or reuses .venv by itself.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.edge-installed
WORK   ?= work
JOBS   ?= 2

.PHONY: setup test test-all replay bench evaluate evaluate-full lint clean scale grow \
        pi-check install-device uninstall-device

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

setup: $(STAMP)

## The default test suite (under 10 minutes on 2 cores).
test: $(STAMP)
	$(BIN)/python -m pytest -n $(JOBS) -m "not slow" tests

## Everything, including the slow tests.
test-all: $(STAMP)
	$(BIN)/python -m pytest -n $(JOBS) tests

## The main job: synthetic world -> vocabulary -> graph -> index -> replay of a held-out pass.
replay: $(STAMP)
	$(BIN)/python tools/replay_demo.py --work $(WORK)/replay

## A site surveyed by day grows from its wearers' walks at night (docs/SITE.md; about 6 minutes).
## Another condition: make grow CONDITION=night_lights_off
grow: $(STAMP)
	$(BIN)/python tools/grow_demo.py --work $(WORK)/grow $(if $(CONDITION),--condition $(CONDITION))

## Speed and memory figures of every stage on this machine (docs/REALTIME.md).  The first run
## takes about an hour and needs about 20 GB of disk under $(WORK)/bench: bench_campus keeps a
## 1,000,000-frame index (5.5 GB), bench_vlad a 13.9 GB rows file while it runs.
## One benchmark: make bench ONLY=bench_realtime
bench: $(STAMP)
	$(BIN)/python tools/bench.py --work $(WORK)/bench $(if $(ONLY),--only $(ONLY))

## The fast path against a paper-sized index of real frames (about half an hour the first time).
scale: $(STAMP)
	$(BIN)/python tools/scale_check.py --work $(WORK)/scale

## The paper's comparison on the mini synthetic world (report + figures in $(WORK)/evaluate).
evaluate: $(STAMP)
	$(BIN)/edge evaluate --synthetic mini --out $(WORK)/evaluate --jobs $(JOBS)

## The same at the paper's scale (6 corridors x 10 passes, every frame, HA-4000 / VLAD-256).
## It prints each kind of task's measured cost and the projected wall time on 1..64 workers
## first.  Cut it down:  make evaluate-full ROUTES=C1 METHODS=sf_gabor:ha,dsift:vlad STRIDE=2
## Only the projection: make evaluate-full PLAN=1
## On a cluster:        make evaluate-full SCHEDULER=tcp://HOST:8786 CACHE=/shared/edge-cache
evaluate-full: $(STAMP)
	$(BIN)/edge evaluate --synthetic paper --out $(WORK)/evaluate-full --jobs $(JOBS) \
	  $(if $(ROUTES),--routes $(ROUTES)) $(if $(METHODS),--methods $(METHODS)) \
	  $(if $(STRIDE),--frame-stride $(STRIDE)) $(if $(PLAN),--plan) \
	  $(if $(SCHEDULER),--scheduler $(SCHEDULER)) $(if $(CACHE),--cache $(CACHE))

## edge on emulated Raspberry Pi OS roots (Debian bookworm and trixie, arm64): installs it as
## install-device does, runs edge doctor and the device tests, replays frames against a model
## and index built here and compares them with the same replay on this machine (docs/DEVICE.md).
## Needs root, binfmt_misc, qemu-user-static and debootstrap (installed with apt when missing);
## roots are cached in $(WORK)/pi-check/roots.   Cut down: make pi-check SUITES=bookworm FRAMES=5
## The emulated CPU is a Pi 4's Cortex-A72; a Pi 5's: make pi-check CPU=cortex-a76
pi-check: $(STAMP)
	PYTHONPATH=tools $(BIN)/python -m pi_check --work $(WORK)/pi-check \
	  $(if $(SUITES),--suites $(SUITES)) $(if $(FRAMES),--frames $(FRAMES)) $(if $(CPU),--cpu $(CPU))

## On the Pi, from this checkout: user edge, /opt/edge/venv, udev rules, /etc/edge, systemd units.
install-device:
	$(PYTHON) tools/install_device.py install

## Removes what install-device installed; data under /var/lib stays unless PURGE=1.
uninstall-device:
	$(PYTHON) tools/install_device.py uninstall $(if $(PURGE),--purge)

lint: $(STAMP)
	$(BIN)/ruff check edge tests tools

clean:
	rm -rf $(VENV) $(WORK) .pytest_cache .ruff_cache build *.egg-info
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
