# Two commands do all the set-up: `make run` and `make test`.
PY      ?= python3
VENV    ?= .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
ARGS    ?=

.PHONY: install run test check-install bench lint clean

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	# CPU build of torch first, so nothing later can pull a multi-GB CUDA build.
	$(VPY) -m pip install -q "torch==2.13.0+cpu" || $(VPY) -m pip install -q "torch==2.13.0" --index-url https://download.pytorch.org/whl/cpu
	# the ecosystem extras too: their tests (PettingZoo, Minari, wandb, MLflow) run in `make test`
	$(VPY) -m pip install -q -e ".[dev,bench,ecosystems]"
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(VPY) -m fisher_rl $(ARGS)

test: $(STAMP)
	$(VPY) -m pytest tests $(ARGS)

bench: $(STAMP)
	$(VPY) benchmarks/env_throughput.py --compile
	$(VPY) benchmarks/dataset_io.py
	$(VPY) benchmarks/train_throughput.py
	$(VPY) benchmarks/gym_vector_throughput.py

check-install: $(STAMP)
	$(VPY) -m pytest tests/test_install.py $(ARGS)

lint: $(STAMP)
	$(VPY) -m ruff check src tests benchmarks experiments
	$(VPY) -m ruff format --check src tests benchmarks experiments

clean:
	rm -rf $(VENV) outputs multirun .pytest_cache
