# Two entry points: `make demo` and `make test`. Both create or update .venv only when pyproject.toml changed.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
# torch pinned here, not in pyproject: a looser range resolves to a multi-GB CUDA build, and
# 2.13.0's CPU wheel is what this machine has (library users choose their own build)
TORCH ?= 2.13.0
STAMP := $(VENV)/.stamp-$(shell cat pyproject.toml Makefile | sha1sum | cut -c1-12)

.PHONY: demo test lint bench clean screenshot

$(STAMP): pyproject.toml Makefile
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet 'torch==$(TORCH)'
	$(BIN)/python -m pip install --quiet -e '.[dev,rl,ray,minari]'
	rm -f $(VENV)/.stamp-*
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/hap-gym demo

# the tests keep their decompositions in the checkout, apart from the user's cache; two
# pytest-xdist workers, one test file each at a time (a file's fixtures are built once)
test: $(STAMP)
	$(BIN)/ruff check hap_gym tests
	HAP_GYM_CACHE=$(CURDIR)/.cache/test $(BIN)/python -m pytest -q -n 2 --dist loadfile

lint: $(STAMP)
	$(BIN)/ruff check hap_gym tests
	$(BIN)/ruff format --check hap_gym tests

clean:
	rm -rf $(VENV) .pytest_cache build dist

# the README's pictures of a trace: the demo comparison in the Rerun viewer 7.5 s into episode 0,
# rendered headless
# (Debian: apt-get install xvfb mesa-vulkan-drivers), and one agent's 3D view as docs/scene.png
screenshot: $(STAMP)
	HAP_GYM_CACHE=$(CURDIR)/.cache/test $(BIN)/python -m hap_gym compare bookshelf-ur5 \
		--agents hap,robotsp,greedy --episodes 2 --tasks 10 --seed 0 --rrd runs/demo.rrd
	$(BIN)/python -m hap_gym.viz.screenshot runs/demo.rrd docs/trace.png --at 7.5
	$(BIN)/python -m hap_gym.viz.screenshot runs/demo.rrd docs/scene.png --size 1280x800 \
		--width 1280 --scene bookshelf-ur5:hap
