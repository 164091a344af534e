# lc_predictor: one-command set-up, tests and demo on a machine without a ROS installation.
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
ENV := source tools/env.sh

.PHONY: setup build test test-fast demo lint bench train evaluate soak clean

setup:  ## venv + pinned wheels + colcon build (idempotent)
	bash tools/setup.sh

build: setup

test: setup  ## the whole test suite (CI runs this)
	$(ENV) && python -m pytest -q -p no:cacheprovider $(PYTEST_ARGS)

test-fast: setup  ## everything except node-process and slow tests
	$(ENV) && python -m pytest -q -m 'not ros and not slow' $(PYTEST_ARGS)

lint: setup
	$(ENV) && python -m pytest -q -m linter

demo: setup  ## replay the bundled bag through the three nodes and summarise the predictions
	$(ENV) && python -m lc_predictor.demo

bench: setup  ## estimator, traffic-layer and node latency benchmarks (prints figures)
	$(ENV) && python tools/bench_traffic.py && python tools/bench_estimator.py && python tools/bench_nodes.py

train: setup  ## full training + evaluation report on simulated I-80-like traffic
	$(ENV) && python tools/train_shipped_model.py

soak: setup  ## one hour of simulated traffic through the nodes, memory and cycle time sampled
	$(ENV) && python tools/soak.py

clean:
	rm -rf build install log .cache
