# Quickstart targets. Each creates .venv when missing and installs the project with
# the extras it needs; nothing has to be installed by hand.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PIP_FLAGS ?= --quiet --disable-pip-version-check

.PHONY: demo test lint bench clean clean-cache chromium

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install $(PIP_FLAGS) --upgrade pip

$(VENV)/.installed-%: pyproject.toml | $(PY)
	$(PY) -m pip install $(PIP_FLAGS) -e '.[$*]'
	touch $@

demo: $(VENV)/.installed-plot
	$(VENV)/bin/yamabico demo --out out

lint: $(VENV)/.installed-test
	$(VENV)/bin/ruff check
	$(VENV)/bin/mypy

# The page's test drives Debian's Chromium headless; install it where we may (root), else
# that test skips and says why.
chromium:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
		&& (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
		|| echo "chromium not installed: the page's browser test will skip"; }

# The numba kernels compile (once per clone) while ruff and mypy run. The suite then runs
# on TEST_WORKERS processes, except the tests marked `wallclock` (they time real clocks or
# real links and would measure the other worker): those run alone after it.
TEST_WORKERS ?= 2
test: $(VENV)/.installed-test chromium
	@$(VENV)/bin/yamabico warmup & warm=$$!; \
	$(VENV)/bin/ruff check && $(VENV)/bin/mypy; lint=$$?; \
	wait $$warm; warmed=$$?; [ $$lint -eq 0 ] && [ $$warmed -eq 0 ]
	$(VENV)/bin/pytest -q -n $(TEST_WORKERS) --dist worksteal -m 'not wallclock'
	$(VENV)/bin/pytest -q -m wallclock

bench: $(VENV)/.installed-bench
	$(PY) -m tools.bench

# numba keys a cached kernel on its own file only: after editing a kernel module that
# others call, drop every compiled copy.
clean-cache:
	find planner sim_hal yamabico -name '*.nbi' -delete -o -name '*.nbc' -delete

clean: clean-cache
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
