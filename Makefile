# Everything sets itself up: a local virtual environment is made and armopt
# installed into it on first use (and again whenever pyproject.toml changes).
# The browser test of the HTML report needs Debian's chromium and its driver:
# `make test` installs them with apt-get, only when they are missing.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= out
export MPLBACKEND := Agg

.PHONY: demo test bench browser clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test,dask,mujoco]'
	touch $(STAMP)

# Skipped when both programs are already there; sudo only when not root.
browser:
	@if command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1; then :; else \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  echo "installing Debian's chromium and chromium-driver for the report's browser test"; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends chromium chromium-driver; \
	fi

# Writes into $(OUT)/ (git-ignored), never over the committed results/.
# The demo's table includes a contrast controller (the spring without
# feedforward) that misses tracking.max_rms_m on purpose: track then exits 1,
# which the demo accepts; any other failure stops it.
demo: $(STAMP)
	@$(BIN)/armopt track problems/reach.yaml --out $(OUT) --animate --report; code=$$?; \
	if [ $$code -eq 1 ]; then echo "(exit code 1: a controller above fails its threshold, as its verdict says)"; \
	elif [ $$code -ne 0 ]; then exit $$code; fi
	@echo "open $(OUT)/reach/report.html (figures: $(OUT)/reach/*.png, animation: $(OUT)/reach/animation.gif)"

# ARMOPT_REQUIRE_BROWSER: the browser test fails rather than skips without Chromium.
# Two pytest workers (pytest-xdist), one per core of CI's 2: most tests are one
# process, so run one after another they kept 1.3 of the 2 cores busy: 547 s
# in a fresh clone at 8f373a3, 356 s in two workers (CI's limit is 600 s).
# Not -n auto: with psutil installed it counts physical cores, 1 on a runner
# whose 2 CPUs are one core's two threads. `make test TEST_WORKERS=4` for more.
TEST_WORKERS ?= 2
test: $(STAMP) browser
	ARMOPT_REQUIRE_BROWSER=1 $(BIN)/python -m pytest -q -n $(TEST_WORKERS)

bench: $(STAMP)
	$(BIN)/armopt bench

clean:
	rm -rf $(VENV) .pytest_cache build src/*.egg-info $(OUT)
