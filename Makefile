# make demo | make test | make bench | make reproduce — each creates .venv and installs what it needs.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp
export OPENBLAS_NUM_THREADS ?= 1
export MPLBACKEND ?= Agg

.PHONY: demo test bench reproduce install clean

$(STAMP): setup.py package.xml sim_bridge/_tick.c
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[ros,test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/ifir_experiment joint_nominal --out results/joint_nominal

# The suite on one worker per core (test/conftest.py): the realtime tests one at a time on one of
# them, the rest beside. The suite is CPU-bound (the ROS graphs spin), so more workers than cores
# only add contention. Bytecode is written even where the environment says not to: each worker
# would otherwise compile and assertion-rewrite the same sources again.
TEST_WORKERS ?= $(shell nproc)
test: $(STAMP)
	PYTHONDONTWRITEBYTECODE= $(BIN)/python -m pytest -q test -n $(TEST_WORKERS) --dist loadgroup

bench: $(STAMP)
	for b in bench/*.py; do case $$b in *soak*|*sensitivity*) continue;; esac; echo "== $$b"; $(BIN)/python $$b || exit 1; done

# The defaults, then the same experiments on the ideal plant, with the paper's probe design and with
# the paper's scalar margin eps I (results/variants/), which results/README.md shows beside the
# defaults' table.
reproduce: $(STAMP)
	$(BIN)/ifir_experiment all --out results/variants/ideal_plant --set bridge.plant=ideal
	$(BIN)/ifir_experiment all --out results/variants/paper_probe --set probe.design=paper
	$(BIN)/ifir_experiment all --out results/variants/isotropic_margin --set trainer.passivity.eps_shape=isotropic
	$(BIN)/ifir_experiment all --out results

clean:
	rm -rf $(VENV) build *.egg-info
