# puppetcap: set-up, demo, tests and benchmarks. Every target installs what it needs.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= out
export PYTHONHASHSEED := 0

.PHONY: install demo test fmt lint typecheck pytest bench lock clean interop

$(STAMP): requirements.lock pyproject.toml tools/gltf-validator/package-lock.json
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q --require-hashes -r requirements.lock
	$(BIN)/python -m pip install -q --no-deps -e .
	npm ci --prefix tools/gltf-validator --no-audit --no-fund --loglevel=error
	touch $(STAMP)

# --- Debian's chromium (browser tests drive /usr/bin/chromium through Playwright) ---
CHROMIUM := /usr/bin/chromium
$(CHROMIUM):
	apt-get update && apt-get install -y chromium

# --- Interop clients (issue 18): Blender for FBX export and the Blender/three.js tests ---
# Blender as a Python module (bpy, the `fbx` extra) gets its own environment, .venv/bpy: the bpy
# wheel is built against NumPy 1.x, the project's lock holds 2.x. The wheels (bpy is ~370 MB) are
# kept in WHEEL_CACHE (pip's own HTTP cache does not keep them here) and checked against the lock.
# three.js is bundled locally for tests/interop (npm ci + esbuild; no CDN).
WHEEL_CACHE ?= $(HOME)/.cache/puppetcap/wheels
BPY_STAMP := $(VENV)/bpy/.installed
THREEJS := tests/interop/threejs
THREEJS_STAMP := $(THREEJS)/dist/probe.js
$(BPY_STAMP): tools/blender/requirements.lock
	$(PYTHON) -m venv $(VENV)/bpy
	$(VENV)/bpy/bin/python -m pip download -q --require-hashes -r tools/blender/requirements.lock \
		-d $(WHEEL_CACHE)
	$(VENV)/bpy/bin/python -m pip install -q --require-hashes --no-index --find-links $(WHEEL_CACHE) \
		-r tools/blender/requirements.lock
	touch $(BPY_STAMP)
$(THREEJS_STAMP): $(THREEJS)/package-lock.json $(THREEJS)/probe.js
	npm ci --prefix $(THREEJS) --no-audit --no-fund --loglevel=error
	npm run --prefix $(THREEJS) --silent build
interop: $(BPY_STAMP) $(THREEJS_STAMP) | $(CHROMIUM)

install: $(STAMP) interop

demo: $(STAMP) $(BPY_STAMP)
	bash scripts/demo.sh $(OUT)/demo

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/lint-imports

fmt: $(STAMP)
	$(BIN)/ruff check --fix src tests benchmarks
	$(BIN)/ruff format src tests benchmarks

typecheck: $(STAMP)
	$(BIN)/mypy

pytest: $(STAMP) interop
	$(BIN)/pytest -n 2 --dist loadfile

test: lint typecheck pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

# Re-resolve the pinned dependency set (needs the package registries).
lock:
	$(BIN)/uv pip compile pyproject.toml --extra dev --generate-hashes -o requirements.lock
	$(BIN)/uv pip compile tools/blender/requirements.in --python-version 3.11 --generate-hashes \
		-o tools/blender/requirements.lock

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache
