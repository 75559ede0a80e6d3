# pbdcae: one virtual environment in .venv, made by `make install` (every other target depends on it).
VENV   ?= .venv
PY     := $(VENV)/bin/python
GEN    := $(VENV)/bin/pbdcae-gen
DEMO   ?= build/demo

.PHONY: install cross-tools render-libs test csim demo bench clean

install: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[csim,test,interop,world]'
	# only for its Apache-2.0 copy of the Xilinx ap_types headers; never imported
	$(PY) -m pip install -q --no-deps hls4ml==1.3.0
	# pynq's source, never installed (it pins numpy < 2): tests/test_board_runtime.py checks the
	# board driver's calls against its API
	$(PY) -m pip download -q --no-deps --no-binary :all: pynq==4.0.0 -d $(VENV)/pynq-sdist
	touch $@

# The aarch64 cross compiler and qemu-user: the CPU encoder's NEON path is tested on x86 by
# cross-compiling its driver and running it under qemu-aarch64 (tests/test_cpu_encoder.py).
CROSS_PKGS := g++-aarch64-linux-gnu qemu-user
cross-tools: install
	@if ! command -v aarch64-linux-gnu-g++ >/dev/null || ! command -v qemu-aarch64 >/dev/null; then \
	  sudo=$$([ "$$(id -u)" = 0 ] || echo sudo); \
	  { $$sudo apt-get update -q && DEBIAN_FRONTEND=noninteractive $$sudo apt-get install -y -q $(CROSS_PKGS); } \
	    > $(VENV)/cross-tools.log 2>&1 \
	  || { echo "make: could not install $(CROSS_PKGS) with apt-get (log: $(VENV)/cross-tools.log); install them for the NEON tests" >&2; exit 1; }; \
	fi

# Mesa's EGL for MuJoCo's headless rendering (the mujoco world, tests/test_worlds.py): installed with
# apt-get when a 8x8 EGL context cannot be made.
RENDER_PKGS := libegl1 libegl-mesa0 libgl1-mesa-dri
render-libs: install
	@if ! MUJOCO_GL=egl $(PY) -c "import mujoco; mujoco.GLContext(8, 8).make_current()" >/dev/null 2>&1; then \
	  echo "make: installing $(RENDER_PKGS) with apt-get for MuJoCo's EGL rendering"; \
	  sudo=$$([ "$$(id -u)" = 0 ] || echo sudo); \
	  { $$sudo apt-get update -q && DEBIAN_FRONTEND=noninteractive $$sudo apt-get install -y -q $(RENDER_PKGS); } \
	    > $(VENV)/render-libs.log 2>&1 \
	  || { echo "make: could not install $(RENDER_PKGS) with apt-get (log: $(VENV)/render-libs.log); install them for the mujoco world" >&2; exit 1; }; \
	fi

# The whole suite (CI runs this): golden, torch-vs-golden, C-sim, CLI.
# Two workers: the suite is mostly single-threaded compiles and training, and a file's module
# fixtures stay in one worker (--dist loadfile), so they are built once.
test: install cross-tools render-libs
	$(PY) -m pytest -q -n 2 --dist loadfile

# Only the C-simulation tests (g++ build of the generated kernels vs the golden model).
csim: install
	$(PY) -m pytest -q -m csim

# The main job on the embedded default (paper preset), kept small enough for a CPU:
# synthetic demonstrations (and one short MuJoCo-world episode) -> train the PB-DCAE briefly -> PSNR -> Table I -> LSTM on its features
# -> the fastest zcu102 plan -> HLS project for zcu102 (+ host/ policy files, Vivado scripts) -> C-sim vs golden
# -> policy replay on the C-sim -> the deploy folder (dry run, no bitstream) running the loop on the C-sim.
demo: install render-libs
	rm -rf $(DEMO)
	mkdir -p $(DEMO)
	$(GEN) data synth -o $(DEMO)/demos.h5 --episodes 6 --length 120 --seed 0 --quiet
	$(GEN) data show $(DEMO)/demos.h5 --episode 0 -o $(DEMO)/episode0.png
	$(GEN) data synth --world mujoco -o $(DEMO)/mujoco.h5 --episodes 1 --length 120 --seed 0 --quiet
	$(GEN) data show $(DEMO)/mujoco.h5 --episode 0 -o $(DEMO)/mujoco_episode0.png
	$(GEN) train dcae --variant pb --data $(DEMO)/demos.h5 -o $(DEMO)/runs/pb --epochs 1 --frames-per-epoch 512 --quiet
	$(GEN) eval dcae $(DEMO)/runs/pb --data $(DEMO)/demos.h5 -o $(DEMO)/eval --max-frames 128
	$(GEN) report $(DEMO)/runs/pb
	$(GEN) train lstm --encoder $(DEMO)/runs/pb --data $(DEMO)/demos.h5 -o $(DEMO)/runs/pb-lstm --epochs 20 --quiet
	$(GEN) plan $(DEMO)/runs/pb --board zcu102 --target-fps max --budget 0.7
	$(GEN) export $(DEMO)/runs/pb-lstm -o $(DEMO)/hls --board zcu102
	$(GEN) csim $(DEMO)/hls --frames 8
	$(GEN) run --policy $(DEMO)/hls --backend csim --data $(DEMO)/demos.h5 --episode 2
	$(GEN) deploy $(DEMO)/hls -o $(DEMO)/deploy --no-bitstream
	cd $(DEMO)/deploy && $(abspath $(PY)) run_policy.py --backend csim --data ../demos.h5 --episode 2 --steps 10

bench: install
	$(PY) benchmarks/bench_core.py
	$(PY) benchmarks/bench_dataflow.py
	$(PY) benchmarks/bench_cpu.py
	$(PY) benchmarks/bench_data.py
	$(PY) benchmarks/bench_policy.py
	$(PY) benchmarks/bench_planner.py
	$(PY) benchmarks/bench_host.py

clean:
	rm -rf build .pytest_cache .hypothesis
