# modpack: `make demo` and `make test` set everything up on a fresh machine.
PY       ?= python3.11
VENV     := .venv
BIN      := $(VENV)/bin
STAMP    := $(VENV)/.installed
# torch is pinned and installed first so that no other package's requirement makes pip
# resolve a different (CUDA) build. Where the pinned wheel from PyPI is a CUDA build and a CPU
# one is wanted: make test TORCH_INDEX=https://download.pytorch.org/whl/cpu
TORCH    := torch==2.13.0
TORCH_INDEX ?=

.PHONY: install system-deps demo test test-loaded test-fast bench clean

# Debian packages the tests need: headless Chromium for the phone page, and Mesa's EGL with
# its software rasteriser for MuJoCo's offscreen camera rendering (no GPU or display needed).
# Installed when run as root; otherwise say what is missing (those tests then fail or skip).
GL_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri
system-deps:
	@if command -v chromium >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then \
		echo "installing chromium (browser tests)"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	else echo "note: the browser tests need Debian's chromium: sudo apt-get install chromium"; fi
	@if ldconfig -p 2>/dev/null | grep -q libEGL_mesa.so; then :; \
	elif [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then \
		echo "installing $(GL_PACKAGES) (MuJoCo offscreen rendering)"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(GL_PACKAGES) >/dev/null; \
	else echo "note: simulated cameras need Mesa's EGL: sudo apt-get install $(GL_PACKAGES)"; fi

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null || { echo "modpack needs $(PY) on PATH"; exit 1; }
	test -d $(VENV) || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q "$(TORCH)" $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	$(BIN)/pip install -q -e ".[policy,dev]"
	touch $(STAMP)

install: $(STAMP)

demo: install
	$(BIN)/modpack teleop robot=arx5 "modules=[arms,base,head]" operator=scripted duration=10

# The suite runs on TEST_JOBS workers, each taking whole test files (a file's fixtures are set
# up once). Two, for a two-core machine: the suite is mostly real processes starting, so it
# keeps both cores busy (serially it used one, 29 min; on two workers 18-23 min here).
# make test TEST_JOBS=0 runs it serially, in one process; TEST_JOBS=4 on a machine with the cores.
TEST_JOBS ?= 2
PYTEST   := $(BIN)/python -m pytest -q -n $(TEST_JOBS) --dist loadfile

test: install system-deps
	$(PYTEST)

# The suite with one CPU-bound process beside it (a shared CI host), RUNS times; stops at the
# first failing run. make test-loaded RUNS=5
RUNS ?= 1
test-loaded: install system-deps
	@$(BIN)/python -c "while True: pass" & hog=$$!; trap "kill $$hog" EXIT; \
	for i in $$(seq 1 $(RUNS)); do echo "test-loaded: run $$i of $(RUNS), one CPU-bound process beside it"; \
		$(PYTEST) -p no:cacheprovider || exit 1; done

test-fast: install
	$(PYTEST) -m "not slow"

bench: install
	$(BIN)/modpack bench bus

clean:
	rm -rf $(VENV) build dist *.egg-info
