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

.PHONY: install chromium frontend demo test fmt lint typecheck pytest bench lock clean

$(STAMP): requirements.lock pyproject.toml tools/gltf-validator/package-lock.json
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q --require-hashes -r requirements.lock
	$(BIN)/python -m pip install -q --no-deps -e .
	npm ci --prefix tools/gltf-validator --no-audit --no-fund --loglevel=error
	touch $(STAMP)

# The browser tests and the studio demo drive Debian's Chromium (Playwright cannot download one here).
chromium:
	@test -x /usr/bin/chromium || { \
		SUDO=$$( [ "$$(id -u)" -eq 0 ] || echo sudo ); \
		$$SUDO apt-get update && $$SUDO apt-get install -y chromium; }

$(NPM_STAMP): $(FRONTEND)/package.json $(FRONTEND)/package-lock.json
	npm ci --prefix $(FRONTEND) --no-audit --no-fund --loglevel=error
	touch $(NPM_STAMP)

$(STATIC)/index.html: $(NPM_STAMP) $(FRONTEND_SOURCES)
	npm run --prefix $(FRONTEND) --silent build -- --logLevel warn

frontend: $(STATIC)/index.html

install: $(STAMP) frontend chromium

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

# Re-resolve the pinned dependency set (needs the package registries).
lock:
	$(BIN)/uv pip compile pyproject.toml --extra dev --generate-hashes -o requirements.lock

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache $(FRONTEND)/node_modules $(STATIC)
