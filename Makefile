# Set-up and the two user-facing commands: `make demo`, `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test test-tools lint format openapi bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[server,test,dask,video]'
	$(BIN)/hullskel fetch-models --dest $(VENV)/share/hullskel/models
	# Numba's kernels compiled into the installation's own cache (the package's __pycache__),
	# so `hullskel serve` on a fresh data dir starts warm (bench/startup.py).
	$(BIN)/python -W "ignore:'hullskel.worker.executors.task' found:RuntimeWarning" \
		-m hullskel.worker.executors.task --warm
	touch $(STAMP)

demo: install
	$(BIN)/python -m hullskel.service.demo

# Debian's chromium and blender for the viewer and BVH tests (a no-op when present). When
# they cannot be installed this fails, and so does `make test`, unless
# HULLSKEL_SKIP_TOOL_TESTS=1 says to skip those tests (pytest's summary then says which and why).
test-tools:
	bash scripts/ensure-test-tools.sh

test: install test-tools
	$(BIN)/python -m pytest -q

# docker/Dockerfile built and run for real with podman + runc on a Debian bookworm base made
# here with debootstrap (root; installs podman, runc, debootstrap when missing); the checks
# and figures are in docker/README.md.  About 4 minutes cold, 2 with the base cached.
.PHONY: container-test
container-test: install
	bash scripts/container-test.sh

# ruff's linter and its formatter (`make format` applies it); CI runs this before the tests.
lint: install
	$(BIN)/ruff check service worker tests bench src
	$(BIN)/ruff format --check service worker tests bench src

format: install
	$(BIN)/ruff format service worker tests bench src

openapi: install
	$(BIN)/python -m hullskel.service.openapi_dump openapi/openapi.json

# Every figure in the README comes from one of these (they print their tables).
bench: install
	$(BIN)/python -m pip install --quiet -e '.[bench]'
	$(BIN)/python bench/carve.py
	$(BIN)/python bench/skeleton.py
	$(BIN)/python bench/accuracy.py
	$(BIN)/python bench/accuracy.py --skeleton ours --fit
	$(BIN)/python bench/take_accuracy.py
	$(BIN)/python bench/real_capture.py
	$(BIN)/python bench/keypoints_synthetic.py --split test
	$(BIN)/python bench/fit.py --frames 24
	$(BIN)/python bench/service.py
	$(BIN)/python bench/throughput.py --executors process
	$(BIN)/python bench/startup.py --repeats 5

clean:
	rm -rf $(VENV) build *.egg-info
