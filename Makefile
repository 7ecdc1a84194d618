# selfvoxelo: `make demo` and `make test` are the two set-up commands (see README).
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin

.PHONY: venv test demo bench clean

# The torch pin comes first so that no dependency pulls a multi-GB CUDA build;
# CUDA users override it, e.g. `make venv TORCH_SPEC="torch==2.5.1 --index-url https://download.pytorch.org/whl/cu124"`.
$(BIN)/selfvoxelo: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install $(TORCH_SPEC)
	$(BIN)/python -m pip install -e ".[test]"
	touch $@

venv: $(BIN)/selfvoxelo

test: venv
	$(BIN)/python -m pytest -q

demo: venv
	$(BIN)/python scripts/demo.py --out results/demo

bench: venv
	$(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache
