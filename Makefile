# Everything sets itself up: a local virtual environment is made and armopt
# installed into it on first use (and again whenever pyproject.toml changes).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MPLBACKEND := Agg

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test,dask,mujoco]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/armopt track problems/reach.yaml --out results --animate
	@echo "figures: results/reach/*.png, animation: results/reach/animation.gif"

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/armopt bench

clean:
	rm -rf $(VENV) .pytest_cache build src/*.egg-info
