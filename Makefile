# puppetcap: set-up, demo, tests and benchmarks. Every target installs what it needs.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= out
# The studio page (frontend/, TypeScript + three.js) is bundled by vite into the package.
FRONTEND := frontend
NPM_STAMP := $(FRONTEND)/node_modules/.installed
STATIC := src/puppetcap/studio/static
FRONTEND_SOURCES := $(wildcard $(FRONTEND)/src/*) $(FRONTEND)/index.html $(FRONTEND)/vite.config.ts \
	$(FRONTEND)/tsconfig.json
export PYTHONHASHSEED := 0

.PHONY: install chromium frontend interop demo test fmt lint typecheck pytest bench docs-images lock clean

$(STAMP): requirements.lock pyproject.toml tools/gltf-validator/package-lock.json
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q --require-hashes -r requirements.lock
	$(BIN)/python -m pip install -q --no-deps -e .
	npm ci --prefix tools/gltf-validator --no-audit --no-fund --loglevel=error
	touch $(STAMP)

# --- Debian's chromium: the browser tests, the interop suite and the studio demo drive
# /usr/bin/chromium through Playwright (Playwright cannot download a browser here) ---
CHROMIUM := /usr/bin/chromium
$(CHROMIUM):
	apt-get update && apt-get install -y chromium
chromium: | $(CHROMIUM)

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

$(NPM_STAMP): $(FRONTEND)/package.json $(FRONTEND)/package-lock.json
	npm ci --prefix $(FRONTEND) --no-audit --no-fund --loglevel=error
	touch $(NPM_STAMP)

$(STATIC)/index.html: $(NPM_STAMP) $(FRONTEND_SOURCES)
	npm run --prefix $(FRONTEND) --silent build -- --logLevel warn

frontend: $(STATIC)/index.html

install: $(STAMP) frontend interop

demo: install
	bash scripts/demo.sh $(OUT)/demo

lint: $(STAMP) $(NPM_STAMP)
	$(BIN)/ruff check src tests benchmarks scripts
	$(BIN)/ruff format --check src tests benchmarks scripts
	npm run --prefix $(FRONTEND) --silent lint
	$(BIN)/lint-imports

fmt: $(STAMP)
	$(BIN)/ruff check --fix src tests benchmarks scripts
	$(BIN)/ruff format src tests benchmarks scripts

typecheck: $(STAMP) $(NPM_STAMP)
	$(BIN)/mypy
	npm run --prefix $(FRONTEND) --silent typecheck

pytest: install
	$(BIN)/pytest -n 2 --dist loadfile

test: lint typecheck pytest

bench: install
	$(BIN)/python benchmarks/run.py

# docs/puppet.md's pictures (virtual studio) and its readability table (a few minutes).
docs-images: install
	$(BIN)/python scripts/puppet_docs.py --out docs/images

# Re-resolve the pinned dependency set (needs the package registries).
lock: $(STAMP)
	test -x $(BIN)/uv || $(BIN)/python -m pip install -q uv
	$(BIN)/uv pip compile pyproject.toml --extra dev --generate-hashes -o requirements.lock
	$(BIN)/uv pip compile tools/blender/requirements.in --python-version 3.11 --generate-hashes \
		-o tools/blender/requirements.lock

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache $(FRONTEND)/node_modules $(STATIC)
