# Two entry points (see README): `make demo` and `make test`. Both set everything up first, from the
# lock files under locks/ (exact versions with hashes, generated from pyproject.toml by `make lock`).
PYTHON ?= python3
LOCK := locks/main.txt
REALISM_LOCK := locks/realism.txt
PIP_VERSION := 26.3.1
# `make lock` runs pip-tools from a venv of its own; LOCK_FLAGS=--upgrade (or --upgrade-package NAME) moves pins.
LOCK_VENV := .venv-lock
PIP_TOOLS := pip-tools==7.7.0
LOCK_FLAGS ?=
COMPILE = $(LOCK_VENV)/bin/pip-compile --quiet --generate-hashes --strip-extras --allow-unsafe \
  --no-emit-index-url --no-emit-find-links $(LOCK_FLAGS)
# Test processes (pytest-xdist); 2 suits this project's 2-core machines.
TEST_WORKERS ?= 2
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# The realism probe's MediaPipe pins protobuf < 5, which .venv's TensorBoard cannot import: it gets
# a layer of its own that sees .venv's packages behind its own (docs/eval.md, "Render realism").
REALISM_VENV := .venv-realism
REALISM_PY := $(REALISM_VENV)/bin/python
SYSTEM_PACKAGES := libosmesa6 libegl1 libgl1 libglu1-mesa chromium chromium-driver fonts-noto-cjk
DEMO_OUT ?= out/demo
export PYOPENGL_PLATFORM ?= osmesa
export MUJOCO_GL ?= osmesa

.PHONY: demo test test-fast system venv lock check-lock clean

system:
	@missing=""; for p in $(SYSTEM_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = "0" ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	  else echo "Please run as root:  apt-get install -y$$missing"; exit 1; fi; \
	fi

# The lock holds the `test` and `warp` extras (warp: MuJoCo Warp, small and quick) and the build back-end;
# the project itself goes in last, without dependencies, so nothing is resolved at install time.
$(STAMP): pyproject.toml $(LOCK)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q pip==$(PIP_VERSION)
	$(PY) -m pip install -q --require-hashes --no-deps -r $(LOCK)
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	@touch $(STAMP)

venv: system $(STAMP)

# The realism lock pins MediaPipe and what it needs, at .venv's versions but protobuf; what .venv
# already has is "already satisfied", so only protobuf 4 and MediaPipe's own packages land in the layer.
$(REALISM_VENV)/.installed: $(STAMP) $(REALISM_LOCK)
	@test -x $(REALISM_PY) || $(PYTHON) -m venv $(REALISM_VENV)
	$(PY) -c 'import site; print(f"import site; site.addsitedir({site.getsitepackages()[0]!r})")' \
	  > "$$($(REALISM_PY) -c 'import site; print(site.getsitepackages()[0])')/pose2clip-base.pth"
	$(REALISM_PY) -m pip install -q pip==$(PIP_VERSION)
	$(REALISM_PY) -m pip uninstall -q -y setuptools  # the venv's seed copy would shadow the locked one in .venv
	$(REALISM_PY) -m pip install -q --no-warn-conflicts --require-hashes --no-deps -r $(REALISM_LOCK)
	@touch $@

# Drift is one line, before any test: every installed version equals the lock, and `pip check` passes.
check-lock: venv $(REALISM_VENV)/.installed
	$(PY) tools/locks.py check $(LOCK)
	$(REALISM_PY) tools/locks.py check $(LOCK) $(REALISM_LOCK) --tolerate tensorboard  # protobuf 4 here, by design

# Regenerate the locks from pyproject.toml (keeps today's pins unless LOCK_FLAGS says otherwise).
lock:
	@test -x $(LOCK_VENV)/bin/python || $(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/pip install -q $(PIP_TOOLS)
	$(COMPILE) --extra test --extra warp --all-build-deps -o $(LOCK) pyproject.toml
	$(LOCK_VENV)/bin/python tools/locks.py pins $(LOCK) --except protobuf > $(LOCK_VENV)/realism-constraints.txt
	$(LOCK_VENV)/bin/python -c 'import tomllib; print(*tomllib.load(open("pyproject.toml", "rb"))\
	  ["project"]["optional-dependencies"]["realism"], sep="\n")' > $(LOCK_VENV)/realism.in
	$(COMPILE) -c $(LOCK_VENV)/realism-constraints.txt -o $(REALISM_LOCK) $(LOCK_VENV)/realism.in

demo: venv
	$(VENV)/bin/pose2clip demo -o $(DEMO_OUT)

test: check-lock
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist worksteal --durations=25
	$(REALISM_PY) -m pytest -q tests/test_eval_realism.py tests/test_eval_cli.py -k realism  # the probe, with MediaPipe

test-fast: venv  # the inner loop: the suite without the `heavy` end-to-end checks
	$(PY) tools/locks.py check $(LOCK)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist worksteal -m "not heavy"

clean:
	rm -rf $(VENV) $(REALISM_VENV) $(LOCK_VENV) out
