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

demo: setup  ## replay the bundled bag through the fused pipeline node and summarise the predictions
	$(ENV) && python -m lc_predictor.demo

bench: setup  ## traffic, estimator, conversion and LSTM benchmarks; latency/CPU/memory curve (reports/bench/)
	$(ENV) && python tools/bench_traffic.py && python tools/bench_estimator.py \
		&& python tools/bench_conversions.py --targets 100 400 && python tools/bench_inference.py \
		&& python tools/bench_curve.py

train: setup  ## simulate, pre-train, fine-tune on the real dev recordings, report (tracker input)
	$(ENV) && python tools/train_shipped_model.py

soak: setup  ## one hour of simulated traffic through the nodes, memory and cycle time sampled
	$(ENV) && python tools/soak.py

clean:
	rm -rf build install log .cache
