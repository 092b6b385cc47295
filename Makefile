# The README's commands: `make reproduce`, `make test`, `make test-train`, `make lab` and `make strip`.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
TRAIN_STAMP := $(VENV)/.installed-train
# Extra pip options for the PyTorch install of `make test-train` (for example a CPU-only
# wheel index: on Linux a plain PyPI install of torch is the CUDA build, several GB).
TORCH_PIP_ARGS ?=

.PHONY: setup reproduce reproduce-fast test test-train stability bench lab strip clean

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

# JupyterLab on the notebooks with one Python kernel, this environment's, named after the
# project ("visnav (.venv)"), so every notebook opens on it. Root (a container) needs
# --allow-root; extra options in LAB_ARGS, e.g. make lab LAB_ARGS="--port 8899 --no-browser".
LAB_ROOT := $(if $(filter 0,$(shell id -u)),--allow-root)
lab: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[lab]"
	$(BIN)/python -m ipykernel install --sys-prefix --name visnav --display-name "visnav (.venv)" >/dev/null
	JUPYTER_PATH=$(abspath $(VENV))/share/jupyter $(BIN)/jupyter lab notebooks $(LAB_ROOT) \
	    --KernelSpecManager.ensure_native_kernel=False --KernelSpecManager.allowed_kernelspecs=visnav \
	    --MultiKernelManager.default_kernel_name=visnav $(LAB_ARGS)

# Remove outputs and execution counts from the notebooks (they are committed clean).
strip: $(STAMP)
	$(BIN)/python -c "from visnav.reproduce import strip_notebooks; strip_notebooks('notebooks')"

# The test suite without PyTorch (the tests that need it skip); nothing but the core,
# test and dask extras is installed.
test: $(STAMP)
	$(BIN)/python -m pytest

# The tests that train the road network or check it against torch, with the PyTorch
# release the shipped networks were trained with (constraints/train.txt).
$(TRAIN_STAMP): pyproject.toml constraints/train.txt | $(STAMP)
	$(BIN)/python -m pip install --quiet $(TORCH_PIP_ARGS) -e ".[train]" -c constraints/train.txt
	touch $(TRAIN_STAMP)

test-train: $(TRAIN_STAMP)
	$(BIN)/python -m pytest -m train

# Key figures of every notebook under two BLAS configurations, compared figure by figure
# (docs/stability.md). FAST=1 runs the notebooks' small setting.
stability: $(STAMP)
	$(BIN)/python -m visnav.stability $(if $(FAST),--fast,) --out docs/stability.md

bench: $(STAMP)
	$(BIN)/visnav bench --json reports/bench.json

clean:
	rm -rf reports .pytest_cache .visnav
