# Two entry points (see README): `make demo` and `make test`. Both set everything up first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# The realism probe's MediaPipe pins protobuf < 5, which .venv's TensorBoard cannot import: it gets
# a layer of its own that sees .venv's packages behind its own (docs/eval.md, "Render realism").
REALISM_VENV := .venv-realism
REALISM_PY := $(REALISM_VENV)/bin/python
SYSTEM_PACKAGES := libosmesa6 libegl1 libgl1 libglu1-mesa chromium chromium-driver
DEMO_OUT ?= out/demo
export PYOPENGL_PLATFORM ?= osmesa
export MUJOCO_GL ?= osmesa

.PHONY: demo test test-fast system venv clean

system:
	@missing=""; for p in $(SYSTEM_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = "0" ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	  else echo "Please run as root:  apt-get install -y$$missing"; exit 1; fi; \
	fi

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,warp]'  # warp: MuJoCo Warp, small and quick (pyproject.toml)
	@touch $(STAMP)

venv: system $(STAMP)

$(REALISM_VENV)/.installed: $(STAMP)
	@test -x $(REALISM_PY) || $(PYTHON) -m venv $(REALISM_VENV)
	$(PY) -c 'import site; print(f"import site; site.addsitedir({site.getsitepackages()[0]!r})")' \
	  > "$$($(REALISM_PY) -c 'import site; print(site.getsitepackages()[0])')/pose2clip-base.pth"
	$(REALISM_PY) -m pip install -q --no-warn-conflicts \
	  $$($(PY) -c 'import tomllib; print(*tomllib.load(open("pyproject.toml", "rb"))["project"]["optional-dependencies"]["realism"])')
	@touch $@

demo: venv
	$(VENV)/bin/pose2clip demo -o $(DEMO_OUT)

test: venv $(REALISM_VENV)/.installed
	$(PY) -m pytest -q
	$(REALISM_PY) -m pytest -q tests/test_eval_realism.py tests/test_eval_cli.py -k realism  # the probe, with MediaPipe

test-fast: venv  # the inner loop: the suite without the `heavy` end-to-end checks
	$(PY) -m pytest -q -m "not heavy"

clean:
	rm -rf $(VENV) $(REALISM_VENV) out
