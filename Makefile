# selfvoxelo: `make demo` and `make test` are the two set-up commands (see README).
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin

.PHONY: venv test lint format docs demo heldout bench bench-train bench-calibration mad-icp clean

# The torch pin comes first so that no dependency pulls a multi-GB CUDA build;
# CUDA users override it, e.g. `make venv TORCH_SPEC="torch==2.5.1 --index-url https://download.pytorch.org/whl/cu124"`.
$(BIN)/selfvoxelo: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install $(TORCH_SPEC)
	$(BIN)/python -m pip install -e ".[all,test,dev]"
	touch $@

venv: $(BIN)/selfvoxelo

# MAD-ICP (method mad-icp) ships only a source package. It builds with scikit-build-core < 0.10
# and needs Eigen (Debian: apt install libeigen3-dev). Its pinned requirements (typer, rich,
# PyYAML, rosbags, open3d) would clash with ours and its odometry needs none of them, so it goes
# in without them.
mad-icp: venv
	$(BIN)/python -m pip install "scikit-build-core<0.10" "pybind11>=2.11"
	$(BIN)/python -m pip install --no-deps --no-build-isolation "mad-icp==0.0.10"

test: venv
	$(BIN)/python -m pytest -q

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: venv
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# docs/configuration.md is generated from the config models (a test fails when it is stale).
docs: venv
	$(BIN)/python -m selfvoxelo.config_docs > docs/configuration.md

# A held-out simulated town (a seed no shipped model saw), the shipped network alone and with
# mapping, the same map started from the last motion, and two classic peers, scored and plotted in
# results/demo/.
DEMO := results/demo
demo: venv
	$(BIN)/selfvoxelo simulate $(DEMO)/data --sequences 00 --frames 400 --seed 2026 --profile urban --overwrite
	$(BIN)/selfvoxelo show $(DEMO)/data --sequence 00 --frame 200 --out $(DEMO)/sweep_200.png
	$(BIN)/selfvoxelo benchmark --data $(DEMO)/data --sequences 00 --methods net net+mapping cv+mapping gicp kiss-icp --out $(DEMO) --quiet --overwrite

# The README's table: two held-out simulated towns (about 37 min on 2 cores), and the real KITTI
# sample's 07 where it is beside the checkout.
METHODS := net net+mapping cv+mapping icp-po2pl gicp kiss-icp
KITTI_SAMPLE ?= ../shared/data/kitti_sweeps
heldout: venv
	$(BIN)/selfvoxelo simulate results/bench --sequences 00 --frames 1200 --seed 7 --profile urban --overwrite
	$(BIN)/selfvoxelo simulate results/bench --sequences 01 --frames 1200 --seed 7 --profile highway --overwrite
	$(BIN)/selfvoxelo benchmark --data results/bench --sequences 00 01 --methods $(METHODS) --out results/heldout --quiet --overwrite
	if [ -d $(KITTI_SAMPLE) ]; then $(BIN)/selfvoxelo benchmark --data $(KITTI_SAMPLE) --sequences 07 \
	    --methods $(METHODS) --out results/kitti07 --quiet --overwrite; fi

bench: venv
	$(BIN)/python benchmarks/run_all.py

# The training benchmark: about 35 minutes on 2 cores (simulation, 30 min of training, scoring).
bench-train: venv
	$(BIN)/python benchmarks/bench_training.py

# The simulator against KITTI: the suite at scale 0.05 with every ablation, about 40 minutes.
bench-calibration: venv
	$(BIN)/python benchmarks/bench_calibration.py

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache
