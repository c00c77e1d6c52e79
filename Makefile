# Every target creates/refreshes the virtual environment it needs (.venv) first.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# DDS (the deploy extra): Debian's cyclonedds-dev, and a folder laid out as the binding's build
# expects ($CYCLONEDDS_HOME/include, bin, lib)
DDS_LIBDIR := /usr/lib/$(shell gcc -print-multiarch 2>/dev/null)
DDS_HOME := $(VENV)/cyclonedds-home
DDS_STAMP := $(VENV)/.deploy-installed
GPU_STAMP := $(VENV)/.gpu-installed
# torch's wheel index. Empty (the default): torch comes from pip's configured indexes like every
# other dependency (PyPI's torch for Linux x86_64 is the CUDA build). A URL: torch, at the version
# pyproject.toml pins, is installed from that index first, e.g. PyTorch's CPU wheels:
#   make test TORCH_INDEX=https://download.pytorch.org/whl/cpu     (a new .venv: make clean first)
TORCH_INDEX ?=
TORCH_VERSION := $(shell sed -n 's/^ *"torch==\([^"]*\)".*/\1/p' pyproject.toml)

.PHONY: demo test lint bench clean deploy-deps gpu-deps

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(if $(TORCH_INDEX),$(PY) -m pip install -q --index-url $(TORCH_INDEX) torch==$(TORCH_VERSION))
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

$(DDS_STAMP): $(STAMP)
	@test -e $(DDS_LIBDIR)/libddsc.so || { echo "no $(DDS_LIBDIR)/libddsc.so: apt install cyclonedds-dev"; exit 1; }
	mkdir -p $(DDS_HOME)
	ln -sfn /usr/include $(DDS_HOME)/include
	ln -sfn /usr/bin $(DDS_HOME)/bin
	ln -sfn $(DDS_LIBDIR) $(DDS_HOME)/lib
	CYCLONEDDS_HOME=$(abspath $(DDS_HOME)) $(PY) -m pip install -q -e '.[dev,deploy]'
	touch $(DDS_STAMP)

deploy-deps: $(DDS_STAMP)

# MuJoCo Warp (--backend warp); on a CPU machine its CPU device runs the parity tests
$(GPU_STAMP): $(STAMP)
	$(PY) -m pip install -q -e '.[dev,gpu]'
	touch $(GPU_STAMP)

gpu-deps: $(GPU_STAMP)

demo: $(STAMP)
	$(VENV)/bin/dbhl demo --out out/demo

# The DDS tests run where Debian's libddsc is installed and skip elsewhere (CI requires them).
test: $(STAMP)
	@if [ -e $(DDS_LIBDIR)/libddsc.so ]; then $(MAKE) --no-print-directory $(DDS_STAMP); \
	else echo "note: no libddsc (apt install cyclonedds-dev): the DDS tests skip"; fi
	$(VENV)/bin/ruff check .
	$(VENV)/bin/pytest

bench: $(STAMP)
	$(VENV)/bin/dbhl bench

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
