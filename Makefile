# The two commands of the README. Each creates .venv when missing and installs the project.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-timing lint bench install clean chromium kernels

PIP := $(PY) -m pip install -q

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# the CPU build of torch first, so that pip never pulls a CUDA build
	$(PIP) torch==2.13.0
	$(PIP) -e '.[test,ray]'
	# MAVProxy's declared dependencies pull opencv and vtk, which a headless client does not need
	$(PIP) --no-deps MAVProxy
	touch $(STAMP)

install: $(STAMP)

# the compiled kernels of the tracker, the decision stack, the learner's update, the MAVLink framing and the sensors:
# compiled once into the packages' __pycache__, loaded after. Each module compiles in its own process, JOBS at a
# time (about 2 min on 2 cores, 3-4 min one after the other); the longest first.
JOBS ?= 2
KERNEL_MODULES := estimator.kernels sim_vehicles.protocol.kernels policies.kernels policies.update_kernel \
	sim_vehicles.kernels
KERNEL_TARGETS := $(addprefix kernel-,$(KERNEL_MODULES))
.PHONY: $(KERNEL_TARGETS)

kernels: $(STAMP)
	@$(MAKE) --no-print-directory -j$(JOBS) $(KERNEL_TARGETS)

$(KERNEL_TARGETS): kernel-%:
	$(PY) -m $*

demo: kernels
	$(VENV)/bin/cuas demo --out demo-out

# headless Chromium for the viewer's screenshot test (Debian's package; skipped where it cannot be had)
chromium:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) ; } || \
	  echo "chromium not installed: the viewer screenshot test will be skipped"

# The test tiers (tests/conftest.py): unit (no marker) and integration (a process or loopback sockets) run here;
# timing (assertions on the machine's speed) runs in `make test-timing`, slow (minutes a test) with `-m slow`.
# pytest runs on JOBS workers (pytest-xdist; the modules that share an expensive fixture stay on one worker),
# after the kernels are compiled (beside the chromium check). Then the lint: ruff check, ruff format --check and
# the import-linter contracts. Every step runs even when one before it failed; the exit status says if any did.
PYTEST := $(PY) -m pytest -q -rs --durations=20 -n $(JOBS) --dist loadgroup

test: $(STAMP)
	@$(MAKE) --no-print-directory -j$(JOBS) chromium $(KERNEL_TARGETS)
	@status=0; \
	$(PYTEST) || status=$$?; \
	$(MAKE) --no-print-directory lint || status=$$((status ? status : 1)); \
	exit $$status

# the tests that assert the machine's speed: one at a time (no workers beside them), on a quiet machine
test-timing: kernels
	$(PY) -m pytest -q -rs -m timing

lint: $(STAMP)
	@status=0; \
	$(VENV)/bin/ruff check . || status=1; \
	$(VENV)/bin/ruff format --check . || status=1; \
	$(VENV)/bin/lint-imports || status=1; \
	exit $$status

bench: kernels
	$(VENV)/bin/cuas bench world

clean:
	rm -rf $(VENV) demo-out runs
