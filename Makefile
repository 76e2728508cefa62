PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench clean browser docs

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,rotorpy,control,docs]'
	touch $(STAMP)

run: $(STAMP)
	mkdir -p out
	$(BIN)/lossympc sets thesis-ch2 --out out/thesis-ch2-sets.json --plot out/thesis-ch2-sets.png
	$(BIN)/lossympc reproduce --out out

# Debian's Chromium for the report's browser test; without root or network the test skips.
browser:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium \
	  >/dev/null; } || echo "chromium unavailable: the browser test will be skipped"

# the documentation site into site/, every warning an error (tutorials run in pytest)
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet

test: $(STAMP) browser
	$(BIN)/ruff check src tests benchmarks
	$(MAKE) --no-print-directory docs
	$(BIN)/python -m pytest

bench: $(STAMP)
	mkdir -p out
	$(BIN)/python benchmarks/bench_sets.py --out out/bench_sets.json
	$(BIN)/python benchmarks/bench_controller.py --out out/bench_controller.json
	$(BIN)/python benchmarks/bench_qp.py
	$(BIN)/python benchmarks/bench_lyapunov.py --out out/bench_lyapunov.json
	$(BIN)/python benchmarks/bench_campaign.py --out out/bench_campaign.json
	$(BIN)/python benchmarks/bench_loop.py --out out/bench_loop.json

clean:
	rm -rf $(VENV) out site
