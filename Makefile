# nsrl: `make demo` runs the main job, `make test` the test suite, `make bench` the benchmarks,
# `make docs` the documentation site (site/).
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test smoke bench bench-setup lint docs clean

install: $(STAMP)

$(STAMP): pyproject.toml requirements.lock
	@command -v $(PY) >/dev/null || { echo "make: needs $(PY) (Python >= 3.11; another: make PY=python3.12 ...)"; exit 1; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -r requirements.lock
	$(BIN)/python -m pip install -q -e ".[dev]"
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m nsrl.demo

# Two processes (pytest-xdist), one test file to each at a time: the 2-core machine it is sized for.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

smoke: $(STAMP)
	rm -rf runs/smoke
	$(BIN)/nsrl reproduce fig5 --budget smoke --out runs/smoke --workers 2
	test -s runs/smoke/fig5.png && test -s runs/smoke/fig5.csv && grep -q "paper's claims" runs/smoke/fig5.md

docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports

SBX := benchmarks/.venv-sbx

bench-setup: $(SBX)/.installed

$(SBX)/.installed: benchmarks/requirements-sbx.txt
	test -x $(SBX)/bin/python || $(PY) -m venv $(SBX)
	$(SBX)/bin/python -m pip install -q -r benchmarks/requirements-sbx.txt
	@touch $@

bench: $(STAMP) bench-setup
	$(BIN)/python benchmarks/peers.py
	$(BIN)/python benchmarks/throughput.py
	$(BIN)/python benchmarks/agent_cost.py --agents sac tde tde-ogd tde-ogd@ogd.dtype=float64
	$(BIN)/python benchmarks/agent_cost.py --agents sac lilac slac lstm-sac
	$(BIN)/python benchmarks/update_variants.py --compile
	$(BIN)/python benchmarks/bf16_paths.py
	$(BIN)/python benchmarks/pack_update.py
	$(BIN)/python benchmarks/packs.py
	$(BIN)/python benchmarks/packs.py --envs nav2d --agent tde-ogd --packs 2 5 --set tde.fit.gan_steps=100 tde.fit.ae_steps=500 tde.fit.transitions=500 "tde.refit_at=[1500]"
	$(BIN)/python benchmarks/ensemble_fit.py
	$(BIN)/python benchmarks/cyclegan_pairs.py

clean:
	rm -rf $(VENV) runs .pytest_cache
