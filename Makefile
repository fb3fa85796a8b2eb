# iddp-bench — the two commands a user needs: `make tables` and `make test`.
PY      := .venv/bin/python
STAMP   := .venv/.installed
SHELL   := /bin/bash

.PHONY: venv test run tables claims report sweep collect regress regress-update bench gl clean

venv: $(STAMP)

# (Re)install only when pyproject.toml changes.
$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

## make test: unit tests, then the convergence regression check against results/baseline/regress.json
test: $(STAMP)
	$(PY) -m pytest -q
	$(PY) -m runners.regress

## make regress: the convergence regression check alone (exit 1 on a regression)
regress: $(STAMP)
	$(PY) -m runners.regress

## make regress-update: rerun the subset and rewrite the committed baseline (prints the diff)
regress-update: $(STAMP)
	$(PY) -m runners.regress --update

## make bench: timings of every solver in one process -> paper/BENCH.md (QUICK=1: a first look)
bench: $(STAMP)
	$(PY) -m runners.bench $(if $(filter 1,$(QUICK)),--quick,)

## offscreen GL for the MuJoCo filmstrips (Debian packages; best effort: figures fall back to
## matplotlib stick figures without it)
GL_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1
gl:
	@if dpkg -s $(GL_PACKAGES) >/dev/null 2>&1; then echo "offscreen GL: present"; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  (apt-get update -qq && apt-get install -y -qq $(GL_PACKAGES)) || echo "[warning] could not install $(GL_PACKAGES)"; \
	else echo "[warning] offscreen GL missing ($(GL_PACKAGES)): motion figures use the matplotlib fallback"; fi

## make run: solve the default configuration (configs/config.yaml); pass ARGS='key=value ...'
run: $(STAMP)
	$(PY) -m runners.solve $(ARGS)

## make tables: run every experiment whose records are not cached (table1 — which also feeds
## Tables II and III —, figure1, figure2, figure5, peers, limits), then collect, tables, figures and paper/REPORT.md.
## results/timing.md: where the time went, per experiment and method (core-seconds from the records' clocks).
## The single-run experiments of CONCURRENT run at the same time, each in one process (their output is
## printed when all have finished); the others one after the other, each on all cores.
## QUICK=1: the ~2-minute subset (+experiment=quick and figure1). ARGS='...' is passed to every sweep
## (e.g. ARGS='hydra.launcher.n_jobs=2' or ARGS='hydra/launcher=slurm').
EXPERIMENTS ?= table1 figure1 figure2 figure5 peers limits
CONCURRENT ?= figure1 figure2 figure5
ifeq ($(QUICK),1)
EXPERIMENTS := quick figure1
endif
tables: $(STAMP) gl
	@start=$$(date +%s); times=""; \
	experiment() { \
	  $(PY) -m runners.manifest check $$1 $(ARGS) && return 0; \
	  echo "== make tables: experiment $$1"; \
	  rm -rf results/sweeps/$$1; \
	  if $(PY) -m runners.solve -m +experiment=$$1 hydra.sweep.dir=results/sweeps/$$1 $$2 $(ARGS); then \
	    $(PY) -m runners.manifest write $$1 results/sweeps/$$1 $(ARGS); \
	  else echo "[warning] experiment $$1 stopped (exit $$?): its missing runs show as 'not run'"; fi; \
	}; \
	one_process="hydra.launcher.n_jobs=1"; case "$(ARGS)" in *hydra.launcher*|*hydra/launcher*) one_process="";; esac; \
	together=""; \
	for e in $(EXPERIMENTS); do \
	  case " $(CONCURRENT) " in *" $$e "*) together="$$together $$e"; continue;; esac; \
	  t0=$$(date +%s); experiment $$e; times="$$times, $$e $$(( $$(date +%s) - t0 )) s"; \
	done; \
	if [ -n "$$together" ]; then \
	  t0=$$(date +%s); mkdir -p results/sweeps; \
	  for e in $$together; do experiment $$e "$$one_process" > results/sweeps/$$e.log 2>&1 & done; wait; \
	  for e in $$together; do cat results/sweeps/$$e.log; done; \
	  times="$$times,$$together (concurrently) $$(( $$(date +%s) - t0 )) s"; \
	fi; \
	echo "== make tables: collect, tables, figures, report"; t0=$$(date +%s); \
	$(PY) -m runners.reporting.collect && $(PY) -m runners.reporting.tables > /dev/null && $(PY) -m runners.reporting.figures \
	  && { $(PY) -m runners.physics.motion_figures --paper || true; } \
	  && $(PY) -m runners.reporting.report && { $(PY) -m runners.reporting.timing || true; } && cat paper/tables/table1.md; \
	status=$$?; \
	echo "make tables: $$(( $$(date +%s) - start )) s ($${times#, }, collect/tables/figures/report $$(( $$(date +%s) - t0 )) s)"; \
	exit $$status

## make claims: the claims of §IV over CLAIMS_SEEDS (START:STOP, default 0:100): runs what is not cached
## (+experiment=claims: the Table I grid under every protocol; figure1, figure2 for C5, C6), then writes
## paper/tables/claims_seeds_START-STOP.md with intervals from that many instances. ARGS='...' is passed to the sweeps.
## Rules: paper/PROTOCOL.md "Claims and verdict rules"; thresholds: configs/claims.yaml.
CLAIMS_SEEDS ?= 0:100
claims: $(STAMP)
	@start=$$(date +%s); seeds=$(CLAIMS_SEEDS); first=$${seeds%%:*}; stop=$${seeds##*:}; \
	for e in figure1 figure2; do \
	  $(PY) -m runners.manifest check $$e $(ARGS) || $(PY) -m runners.solve -m +experiment=$$e $(ARGS) || exit $$?; \
	done; \
	$(PY) -m runners.solve -m +experiment=claims "seed=range($$first,$$stop)" $(ARGS) \
	  || echo "[warning] the claims sweep stopped (exit $$?): its missing runs count as 'not run'"; \
	$(PY) -m runners.reporting.collect && $(PY) -m runners.reporting.claims --seeds $(CLAIMS_SEEDS) \
	  --out paper/tables/claims_seeds_$$first-$$stop.md; \
	status=$$?; echo "make claims: $$(( $$(date +%s) - start )) s (seeds $(CLAIMS_SEEDS))"; exit $$status

## make report: the claims table (paper/tables/claims.md, the paper's seeds) and paper/REPORT.md from the
## collected runs, solving nothing; `python -m runners.reporting.reference report` does the same from results/reference/.
report: $(STAMP)
	$(PY) -m runners.reporting.collect && $(PY) -m runners.reporting.claims && $(PY) -m runners.reporting.report

## make sweep ARGS='...': any Hydra multirun of runners.solve, e.g.
##   make sweep ARGS="+experiment=table1 seed='range(20)' dt=0.01,0.025"
sweep: $(STAMP)
	$(PY) -m runners.solve -m $(ARGS)

## make collect: gather results/records/*.json into results/runs.parquet
collect: $(STAMP)
	$(PY) -m runners.reporting.collect

clean:
	rm -rf outputs multirun results/records results/runs.parquet
