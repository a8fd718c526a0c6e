# wetdem: wet granular DEM study package. Every target runs /usr/bin/python3 (YADE's interpreter).
PY      := /usr/bin/python3
DEBS    := yade python3-numpy python3-scipy python3-matplotlib python3-pandas python3-pytest python3-pytest-xdist python3-numba \
           python3-nbclient python3-nbformat python3-ipykernel python3-vtk9
STAMP   := .setup.stamp
SUDO    := $(shell [ "$$(id -u)" = 0 ] && echo "" || (command -v sudo >/dev/null && echo sudo || echo NOSUDO))
BACKEND ?= fast
THREADS ?= 1
QUICK   ?= 0
QFLAG   := $(if $(filter 1,$(QUICK)),--quick,)
SDIR    := results/$(if $(filter 1,$(QUICK)),studies_quick,studies)
STUDIES := compression impact collapse strength

.PHONY: study setup test demo notebooks bench bench-instr bench-ab bench-speedup workprecision stability clean help $(addprefix study-,$(STUDIES)) studies study-status threshold

help:
	@echo "make demo   - set up, then run one small scene of each kind and draw its pictures"
	@echo "make test   - set up, then run the test suite (smoke sizes, < 15 min)"
	@echo "make notebooks - run the results-comparison notebooks headless into results/notebooks/"
	@echo "make bench  - throughput of every engine and its outside peers, written to results/bench/"
	@echo "make bench-instr [TREE=dir] - instructions a step and a force-carrying pair of the fast engine, by callgrind (results/bench/instructions.csv)"
	@echo "make bench-speedup - speed-up and efficiency of the fast engine against threads, 20 k and 100 k grains, Amdahl fit (results/bench/speedup.*)"
	@echo "make bench-ab REV=rev - the fast engine at rev against the working tree, side by side (results/bench/ab.csv)"
	@echo "make bench-ab FASTMATH=1 - the same, the working tree compiled with fast-math against itself (ab_fastmath.csv)"
	@echo "make -j2 workprecision / make stability - error against run time; stiff and extreme cases"
	@echo "make setup  - install YADE and the Python packages from Debian (idempotent)"
	@echo "make -j2 study-compression|study-impact|study-collapse|study-strength [QUICK=1] [BACKEND=fast|yade|reference] [THREADS=n]"
	@echo "make study STUDY=FILE.toml [QUICK=1] [JOBS=n] - a study file of your own (plan first: ./wetdem study plan FILE)"
	@echo "make threshold [QUICK=1] [THRESHOLD_SEEDS='0 1 2'] [THRESHOLD_TOL=0.05] - the wet column's cohesive threshold (bisection, per packing); make -j2 studies - all of them"
	@echo "make slurm-compression|slurm-impact|slurm-collapse [QUICK=1] [PARTITION=p] [ACCOUNT=a] [DRY_RUN=1] - the same rows on Slurm"

# A study file of one's own (docs/studies.md): the rows not done, JOBS at a time, then its
# figures. BACKEND given on the command line overrides the file's.
JOBS ?= 1
study: setup
	@test -n "$(STUDY)" || { echo "make study STUDY=FILE.toml [QUICK=1] [JOBS=n]" >&2; exit 2; }
	$(PY) -m wetlib study run $(STUDY) $(QFLAG) -j $(JOBS) --threads $(THREADS) \
	  $(if $(filter command line,$(origin BACKEND)),--backend $(BACKEND),)

# Idempotent: installs only what dpkg does not already report as installed.
setup: $(STAMP)
$(STAMP):
	@missing=$$(for p in $(DEBS); do dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "ok installed" || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  if [ "$(SUDO)" = NOSUDO ]; then echo "make setup: need root or sudo to apt-get install:$$missing" >&2; exit 1; fi; \
	  echo "installing:$$missing"; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends $$missing; \
	fi
	@$(PY) -c "import numpy, scipy, matplotlib, pandas, pytest, numba, nbclient, nbformat, ipykernel, vtk" && $(PY) -c "from wetlib.engines.yade_env import import_yade; import_yade()" >/dev/null
	@$(PY) -m wetlib.engines.fast
	@touch $@

test: setup
	@$(PY) -m wetlib.engines.fast
	$(PY) -m pytest -q -n 2 --dist loadgroup tests

demo: setup
	$(PY) -m wetlib demo --out runs/demo

# executed copies (with their figures) in results/notebooks/, not committed; to work in them:
# apt-get install jupyter-notebook, then jupyter-notebook notebooks/
notebooks: setup
	@mkdir -p results/notebooks
	cd notebooks && for nb in *.ipynb; do echo "notebook $$nb"; \
	  $(PY) -c "import sys, nbformat, nbclient; nb = nbformat.read(sys.argv[1], 4); nbclient.NotebookClient(nb, timeout=600, kernel_name='python3').execute(); nbformat.write(nb, '../results/notebooks/' + sys.argv[1])" $$nb || exit 1; \
	done
	@echo "executed notebooks in results/notebooks/ (open: jupyter-notebook notebooks/)"

# the outside peers' engines are installed here, on demand, not by setup (LIGGGHTS: Debian's
# `liggghts`; YADE's native wet law comes with yade)
PEER_DEBS := liggghts
bench: setup
	@missing=$$(for p in $(PEER_DEBS); do dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "ok installed" || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  if [ "$(SUDO)" = NOSUDO ]; then echo "make bench: no root or sudo: peer rows without$$missing"; else \
	  echo "installing the bench's peers:$$missing"; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends $$missing || echo "make bench: could not install$$missing: its rows are skipped"; fi; \
	fi
	$(PY) -m wetlib bench --out results/bench

# one change measured: the two versions take turns in one run (see wetlib/drivers/bench_ab.py)
REV ?= HEAD
bench-instr: setup
	$(PY) -m wetlib.drivers.bench_instr $(if $(TREE),--tree $(TREE),)

bench-speedup: setup
	$(PY) -m wetlib.drivers.speedup

bench-ab: setup
	$(PY) -m wetlib.drivers.bench_ab $(if $(filter 1,$(FASTMATH)),--fastmath,$(REV))

# One target a scene (make -j2 runs two side by side: measured to scale at efficiency 0.95),
# re-run when the sweep's code changes; the summary and figures are redrawn after them.
WP_SCENES := compression impact collapse collapse_wet
WP_DIR    := results/workprecision
workprecision: $(patsubst %,$(WP_DIR)/wp_%.csv,$(WP_SCENES))
	$(PY) -m wetlib.drivers.workprecision summary
$(WP_DIR)/wp_%.csv: wetlib/drivers/workprecision.py wetlib/run/runner.py | $(STAMP)
	@mkdir -p $(WP_DIR)
	@echo "workprecision: $* -> $(WP_DIR)/wp_$*.log"
	@$(PY) -m wetlib.drivers.workprecision run $* > $(WP_DIR)/wp_$*.log 2>&1 \
	  || { echo "workprecision $* FAILED, end of its log:"; tail -n 15 $(WP_DIR)/wp_$*.log; exit 1; }

stability: setup
	$(PY) -c "from wetlib.drivers.stability import stability; stability('results/stability')"

clean:
	rm -rf $(STAMP) cache wetlib/__pycache__ wetlib/*/__pycache__ tests/__pycache__ .pytest_cache

# Studies: one make target a row of studies/<name>.csv that is not done. "Done" is decided by
# content, never by file times (git keeps none): a row is done when its summary.json records
# the hash of its definition, its backend and wetlib.MODEL_VERSION (`python3 -m wetlib.drivers.study
# status NAME`). Stale rows (the hash differs) are kept unless RERUN_STALE=1; each is named
# with what changed. The figures and tables are redrawn after the rows.
RERUN_STALE ?= 0
ifneq ($(filter study-% studies,$(MAKECMDGOALS)),)
TODO = $$(shell $(PY) -m wetlib.drivers.study todo $(1) $(QFLAG) --backend $(BACKEND) $(if $(filter 1,$(RERUN_STALE)),--stale,) || echo TABLE-ERROR)
endif
define STUDY_template
$(1)_TODO := $(TODO)
ifneq ($$(findstring TABLE-ERROR,$$($(1)_TODO)),)
$$(error studies/$(1).csv is not valid (the line above says why))
endif
$(SDIR)/$(1)/.row-%: | $(STAMP)
	@mkdir -p $(SDIR)/$(1)
	@echo "study $(1): row $$* (BACKEND=$(BACKEND) unless the row pins one) -> $(SDIR)/$(1)/$$*.log"
	@$(PY) -m wetlib.drivers.study run $(1) $$* --backend $(BACKEND) --threads $(THREADS) $(QFLAG) >> $(SDIR)/$(1)/$$*.log 2>&1 \
	  || { echo "study $(1): row $$* FAILED, end of its log:"; tail -n 15 $(SDIR)/$(1)/$$*.log; exit 1; }
study-$(1): $$(patsubst %,$(SDIR)/$(1)/.row-%,$$($(1)_TODO))
	$(PY) -m wetlib.drivers.study figure $(1) $(QFLAG)
endef
$(foreach s,$(STUDIES),$(eval $(call STUDY_template,$(s))))

# the threshold after the collapse rows: its bracket probes are two of them (read back)
studies: $(addprefix study-,$(STUDIES))
	$(MAKE) threshold

# the wet column's cohesive threshold, bisected in gamma_s on each packing (seed) of
# THRESHOLD_SEEDS (resumes: a probe that ran is read back); THRESHOLD_TOL=t: to +-t in H0 / l_c
# (default: the driver's, +-5 % at study size, +-10 % at QUICK)
THRESHOLD_SEEDS ?= 0 1 2
threshold: | $(STAMP)
	@for s in $(THRESHOLD_SEEDS); do \
	  $(PY) -m wetlib.drivers.threshold run $(QFLAG) --seed $$s $(if $(THRESHOLD_TOL),--tolerance $(THRESHOLD_TOL),) --backend $(BACKEND) --threads $(THREADS) || exit 1; \
	done

# On a Slurm cluster: the rows not done as job arrays (python3 -m wetlib.drivers.study submit; README,
# "Running on a cluster"). PARTITION=, ACCOUNT=, DRY_RUN=1 prints the scripts only.
slurm-%: | $(STAMP)
	$(PY) -m wetlib.drivers.study submit $* $(QFLAG) --backend $(BACKEND) --threads $(THREADS) \
	  $(if $(PARTITION),--partition $(PARTITION),) $(if $(ACCOUNT),--account $(ACCOUNT),) $(if $(filter 1,$(DRY_RUN)),--dry-run,)

# done, stale (with what changed) or missing, for every row of every study
study-status:
	@for s in $(STUDIES); do $(PY) -m wetlib.drivers.study status $$s $(QFLAG) --backend $(BACKEND); done
