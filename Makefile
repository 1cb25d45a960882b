# The README's two commands: `make demo` and `make test`. Both create .venv on first use.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export HF_HUB_OFFLINE := 1
export MUJOCO_GL ?= egl

.PHONY: demo test bench bench-learning lint clean

$(STAMP): pyproject.toml constraints.txt
	@PY312=$$(scripts/find_python312.sh) || exit 1; \
	  [ -x $(PY) ] || $$PY312 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[dev]'
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/dexhand demo

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m benchmarks.run --out outputs/bench

# The learning benchmark (issue 9): about 30 min on 2 idle CPU cores; PRESET=gpu on a GPU machine.
PRESET ?= cpu
bench-learning: $(STAMP)
	$(VENV)/bin/dexhand benchmark learning --preset $(PRESET) --out outputs/bench_learning_$(PRESET)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean:
	rm -rf $(VENV) outputs
