# complex-yolo: the commands a person needs. `make help` lists them.
SHELL := /bin/bash
ORT_LIB := third_party/onnxruntime/libonnxruntime.so
MODEL ?= models/complex-yolo-v1.onnx
HTTP_ADDR ?= 0.0.0.0:8080
GRPC_ADDR ?= 0.0.0.0:50051
CARGO ?= cargo

VELODYNE_REF := third_party/velodyne-reference/.done

.PHONY: help setup build serve test lint unit bench fuzz synth train-smoke velodyne-ref

help: ## list the targets
	@grep -E '^[a-z-]+:.*##' $(MAKEFILE_LIST) | sed 's/:.*##/\t/'

setup: $(ORT_LIB) ## fetch ONNX Runtime 1.31.1 from its PyPI wheel into third_party/ (idempotent)

$(ORT_LIB): scripts/setup-ort.sh
	scripts/setup-ort.sh cpu

build: setup ## release build of the server (no Burn)
	$(CARGO) build --release

serve: build ## set up, build and serve the shipped model over HTTP (:8080) and gRPC (:50051)
	./target/release/cyolo serve --model $(MODEL) --http-addr $(HTTP_ADDR) --grpc-addr $(GRPC_ADDR)

lint: setup ## rustfmt check and clippy -D warnings, with and without the trainer
	$(CARGO) fmt --check
	$(CARGO) clippy --all-targets -- -D warnings
	$(CARGO) clippy --features train --all-targets -- -D warnings

velodyne-ref: $(VELODYNE_REF) ## decode the shared Velodyne captures with the PyPI reference decoder (for the oracle test)

$(VELODYNE_REF): scripts/velodyne-reference.sh scripts/velodyne_reference.py
	scripts/velodyne-reference.sh

# The tests also use Debian tools when installed (under CI=1 a missing one fails its test):
# prometheus (promtool), chromium (the viewer) and mosquitto + mosquitto-clients (tests/mqtt.rs
# starts its own broker on a free loopback port). `.ci/run` installs them; by hand:
#   apt-get install prometheus chromium mosquitto mosquitto-clients
unit: setup velodyne-ref ## every unit and integration test, trainer included (ONNX parity, HTTP, eval, train, Velodyne oracle)
	VELODYNE_REFERENCE_DIR=$(CURDIR)/third_party/velodyne-reference $(CARGO) test --features train --lib --bins --tests

test: lint unit ## set up, then lint and run all tests (what CI runs)

bench: setup ## stage micro-benchmarks (BEV, inference, decode) and served end to end (loadtest)
	$(CARGO) run --release -- bench
	$(CARGO) run --release -- loadtest --profile serving --sensors 4

FUZZ_SECONDS ?= 60
fuzz: ## cargo-fuzz every target for FUZZ_SECONDS (default 60) each; prints executions and coverage
	scripts/fuzz.sh $(FUZZ_SECONDS)
