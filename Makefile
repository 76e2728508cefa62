PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench bench-scaling clean browser docs

$(STAMP): pyproject.toml
	@echo "make: creating the virtual environment $(VENV) and installing lossympc into it"
	@echo "make:   with pip (upgrade pip; lossympc -e '.[test,rotorpy,control,docs]' and its"
	@echo "make:   dependencies from PyPI; a few minutes the first time)"
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,rotorpy,control,docs]'
	touch $(STAMP)

run: $(STAMP)
	mkdir -p out
	$(BIN)/lossympc sets thesis-ch2 --out out/thesis-ch2-sets.json --plot out/thesis-ch2-sets.png
	$(BIN)/lossympc reproduce --out out

# Debian's Chromium for the report's browser test (said before it installs); without root,
# network or with CHROMIUM=no the test skips.
browser:
	@if command -v chromium >/dev/null 2>&1; then :; \
	elif [ "$(CHROMIUM)" = no ] || [ "$$(id -u)" != 0 ]; then \
	  echo "make: chromium not installed (needs root, or CHROMIUM=no): the browser test will be skipped"; \
	else \
	  echo "make: installing Debian's chromium with apt-get (system-wide, for the report's browser test;" \
	    "make test CHROMIUM=no skips it)"; \
	  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium \
	    >/dev/null && echo "make: installed $$(command -v chromium)"; } || \
	  echo "make: chromium could not be installed: the browser test will be skipped"; \
	fi

# the documentation site into site/, every warning an error (tutorials run in pytest)
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet

test: $(STAMP) browser
	$(BIN)/ruff check src tests benchmarks
	$(MAKE) --no-print-directory docs
	$(BIN)/python -m pytest

# scaling curves (JSON, CSV, PNG) into $(SCALING_OUT); `make run` afterwards shows them in the
# report. SCALING_OUT=benchmarks/figures refreshes the committed figures; QUICK=1 a short run.
SCALING_OUT ?= out/scaling
bench-scaling: $(STAMP)
	$(BIN)/lossympc bench --scaling --out $(SCALING_OUT) $(if $(QUICK),--quick,)

bench: $(STAMP) bench-scaling
	mkdir -p out
	$(BIN)/python benchmarks/bench_sets.py --out out/bench_sets.json
	$(BIN)/python benchmarks/bench_controller.py --out out/bench_controller.json
	$(BIN)/python benchmarks/bench_qp.py
	$(BIN)/python benchmarks/bench_lyapunov.py --out out/bench_lyapunov.json
	$(BIN)/python benchmarks/bench_campaign.py --out out/bench_campaign.json
	$(BIN)/python benchmarks/bench_loop.py --out out/bench_loop.json

clean:
	rm -rf $(VENV) out site
