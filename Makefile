# One command each: `make demo` (set up + summarise the built-in sample),
# `make test` (set up + run the tests). `make bench` prints the benchmark tables.
.PHONY: setup demo test wheel-check deps-check bench
setup:
	@tools/setup.sh

demo: setup
	.venv/bin/kaihara-kf demo -o demo-out

test: setup
	.venv/bin/python -m pytest -q

# The sdist -> wheel -> fresh venv outside the checkout -> commands + tests (CI runs it).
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
