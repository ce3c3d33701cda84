# plenoci-ns: one-command set-up, tests and demo.
#   make test   create .venv/ (first run only), install everything, run the CPU test suite
#   make demo   same set-up, then run the main job end to end
#   make wheel-smoke   build the wheel, install it with its dependencies in a fresh venv, run a smoke command (CI too)
# A second run reuses .venv/ and installs nothing (the stamp .venv/.installed tracks pyproject.toml).

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
STAMP  := $(VENV)/.installed
GSPLAT_VERSION := 1.5.3
PYTEST_ARGS ?=

.PHONY: test demo install gpu-test clean-venv wheel-smoke

install: $(STAMP)

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

# Order matters (../shared/notes/dependencies.md): nerfstudio 1.1.5 pins gsplat==1.4.0, which has no 3DGUT;
# gsplat 1.5.3 goes over it with --no-deps at the very end (pip check only warns), and the install is checked. System packages: Mitsuba 3 (synthetic data)
# needs Debian's libLLVM 19 (older libLLVM crash its llvm variant); nerfstudio loads point clouds through Open3D,
# which needs libusb-1.0.
$(STAMP): pyproject.toml | $(VENV)/bin/python
	@missing=""; \
	ldconfig -p 2>/dev/null | grep -q 'libLLVM.so.19\|libLLVM-19' || missing="$$missing libllvm19"; \
	ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || missing="$$missing libusb-1.0-0"; \
	if [ -n "$$missing" ] && command -v apt-get >/dev/null 2>&1; then \
	  echo "[make] installing$$missing (apt-get)"; \
	  (apt-get install -y -q $$missing >/dev/null 2>&1 || (apt-get update -q >/dev/null 2>&1 && apt-get install -y -q $$missing >/dev/null 2>&1)) \
	    || { echo "[make] ERROR: could not install$$missing with apt-get (Mitsuba needs libllvm19, Open3D libusb)"; exit 1; }; \
	fi
	@# headless Chromium for the viewer test (tests/test_cli_inputs.py, in a browser); optional: the test is skipped, saying why,
	@# where it cannot be installed
	@command -v chromium >/dev/null 2>&1 || ! command -v apt-get >/dev/null 2>&1 || { echo "[make] installing chromium (apt-get)"; \
	  apt-get install -y -q --no-install-recommends chromium >/dev/null 2>&1 || (apt-get update -q >/dev/null 2>&1 && \
	  apt-get install -y -q --no-install-recommends chromium >/dev/null 2>&1) || echo "[make] WARNING: could not install chromium: the browser test will be skipped"; }
	$(PIP) install -q --upgrade pip
	$(PIP) install -q nerfstudio==1.1.5
	$(PIP) install -q -e '.[test,synth]'
	@# last, and forced: any install that resolves nerfstudio's requirements puts its gsplat==1.4.0 back
	$(PIP) install -q --no-deps --force-reinstall gsplat==$(GSPLAT_VERSION)
	$(PY) -c "from plenoci_ns.compat import require_gsplat; print('[make] gsplat', require_gsplat().__version__)"
	@touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q $(PYTEST_ARGS)

demo: $(STAMP)
	$(PY) -m plenoci_ns.scripts.demo

# build the wheel, install it with its dependencies into a fresh venv and run a smoke command from it (~5 min)
wheel-smoke: $(STAMP)
	PY=$(abspath $(PY)) GSPLAT_VERSION=$(GSPLAT_VERSION) bash tools/wheel_smoke.sh

gpu-test:
	bash tools/device_gpu_tests.sh

clean-venv:
	rm -rf $(VENV)
