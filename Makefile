# The README's commands: `make reproduce`, `make test`, `make lab` and `make strip`.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup reproduce reproduce-fast test bench lab strip clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[test,dask]"
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 >/dev/null
	touch $(STAMP)

setup: $(STAMP)

reproduce: $(STAMP)
	$(BIN)/visnav reproduce

reproduce-fast: $(STAMP)
	$(BIN)/visnav reproduce --fast

# JupyterLab on the notebooks, with this environment's kernel first on the kernel path.
lab: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[lab]"
	JUPYTER_PATH=$(CURDIR)/$(VENV)/share/jupyter $(BIN)/jupyter lab notebooks

# Remove outputs and execution counts from the notebooks (they are committed clean).
strip: $(STAMP)
	$(BIN)/python -c "from visnav.reproduce import strip_notebooks; strip_notebooks('notebooks')"

test: $(STAMP)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/visnav bench --json reports/bench.json

clean:
	rm -rf reports .pytest_cache .visnav
