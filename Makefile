# One command each: `make demo` (set up + summarise the built-in sample),
# `make test` (set up + run the tests). `make bench` prints the benchmark tables.
.PHONY: setup demo test test-slow test-all test-durations wheel-check deps-check bench
# Tests run on both cores (pytest-xdist); tests sharing a module's server, cluster or
# rendered archive stay on one worker (tests/_parallel.py). TEST_WORKERS=0: one process.
TEST_WORKERS ?= 2
PYTEST = .venv/bin/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup

setup:
	@tools/setup.sh

demo: setup
	.venv/bin/kaihara-kf demo -o demo-out

# Every test except the long soak/property runs marked `slow`.
test: setup
	$(PYTEST) -m "not slow"

# Only the `slow` ones.
test-slow: setup
	$(PYTEST) -m slow

# Everything, slow included, in one run (CI runs make test, then make test-slow).
test-all: setup
	$(PYTEST)

# After a full run: its test durations become tests/durations.json, the order a fresh clone (CI) uses.
test-durations:
	.venv/bin/python -m pytest -q --collect-only | grep '::' | .venv/bin/python tests/_parallel.py

# The sdist -> wheel -> fresh venv outside the checkout -> the commands, then the tests
# marked `wheel` (commands, package data, import, API) against the installed package (CI runs it).
wheel-check: setup
	tools/check_wheel.sh

# The dependency ranges at both ends: the wheel with the newest and with the lowest
# versions they allow, commands + the wheel-level tests on each (CI runs it).
deps-check: setup
	tools/check_deps.sh

bench: setup
	.venv/bin/python benchmarks/bench_core.py
	.venv/bin/python benchmarks/score_events.py
	.venv/bin/python benchmarks/bench_render.py
	.venv/bin/python benchmarks/bench_archive.py
	.venv/bin/python benchmarks/bench_service.py
	.venv/bin/python benchmarks/bench_diff.py
