# The two commands of the README. Each creates .venv when missing and installs the project.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench install clean chromium kernels

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# the CPU build of torch first, so that pip never pulls a CUDA build
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[test,ray]'
	# MAVProxy's declared dependencies pull opencv and vtk, which a headless client does not need
	$(PY) -m pip install -q --no-deps MAVProxy
	touch $(STAMP)

install: $(STAMP)

# the compiled kernels of the tracker, the decision stack, the learner's update, the MAVLink framing and the sensors:
# compiled once into the packages' __pycache__ (about 2 min 15 s on machine A), loaded after
kernels: $(STAMP)
	$(PY) -m estimator.kernels
	$(PY) -m policies.kernels
	$(PY) -m policies.update_kernel
	$(PY) -m sim_vehicles.protocol.kernels
	$(PY) -m sim_vehicles.kernels

demo: kernels
	$(VENV)/bin/cuas demo --out demo-out

# headless Chromium for the viewer's screenshot test (Debian's package; skipped where it cannot be had)
chromium:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) ; } || \
	  echo "chromium not installed: the viewer screenshot test will be skipped"

test: kernels chromium
	$(VENV)/bin/python -m pytest -q -rs

bench: kernels
	$(VENV)/bin/cuas bench world

clean:
	rm -rf $(VENV) demo-out runs
