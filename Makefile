# iddp-bench — the two commands a user needs: `make tables` and `make test`.
PY      := .venv/bin/python
STAMP   := .venv/.installed
SHELL   := /bin/bash

.PHONY: venv test unit run tables regress regress-update bench clean

venv: $(STAMP)

# (Re)install only when pyproject.toml changes.
$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

## make test: unit tests (then, once wired, the convergence regression check)
test: $(STAMP)
	$(PY) -m pytest -q

## make run: solve the default configuration (configs/config.yaml); pass ARGS='key=value ...'
run: $(STAMP)
	$(PY) -m runners.solve $(ARGS)

clean:
	rm -rf outputs multirun results/records results/runs.parquet
