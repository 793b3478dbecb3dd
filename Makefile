# Relaxed Hand: every set-up step is a target; `make demo` and `make test` do it all.
SHELL := /bin/bash
.DEFAULT_GOAL := help

# Interpreters: the first that runs among python3.X on PATH and pyenv's installs.
find_python = $(shell for p in python$(1) $$HOME/.pyenv/versions/$(1)*/bin/python$(1); do \
	if [ -x "$$(command -v $$p 2>/dev/null)" ] && $$p -c 'import sys' >/dev/null 2>&1; then echo $$p; break; fi; done)
PY313 ?= $(call find_python,3.13)
PY311 ?= $(call find_python,3.11)

VENV := .venv
VENV_LTS := .venv-lts
# Blender writes user files under ~/.config/blender unless told otherwise.
export BLENDER_USER_RESOURCES := $(CURDIR)/.blender-user
PYTEST_ARGS ?=

.PHONY: help venv venv-lts test test-53 test-lts demo demo-lts bench samples samples-lts extension clean

help:
	@echo "make demo   - build the sample hands, bake, write out/ (Blender 5.3 line; demo-lts: 4.5 LTS)"
	@echo "make test   - the whole test suite under Blender 5.3 and Blender 4.5 LTS"
	@echo "make bench  - benchmarks -> out/bench.json, out/side_by_side.json (BASELINE=<rev>)"
	@echo "make samples - rebuild samples/ (gesture.blend, the default model) and docs/'s plot and animation (samples-lts: 4.5 LTS)"
	@echo "make extension - the installable zips -> dist/ (Blender's own builder, validated)"

$(VENV)/.ready: constraints.txt
	@test -n "$(PY313)" || { echo "Python 3.13 not found (needed for Blender 5.3's bpy)"; exit 1; }
	$(PY313) -m venv $(VENV)
	$(VENV)/bin/pip install -q -c constraints.txt bpy mujoco-core numpy pytest openjd-cli
	touch $@

$(VENV_LTS)/.ready: constraints.txt
	@test -n "$(PY311)" || { echo "Python 3.11 not found (needed for Blender 4.5 LTS's bpy)"; exit 1; }
	$(PY311) -m venv $(VENV_LTS)
	$(VENV_LTS)/bin/pip install -q -c constraints.txt bpy mujoco-core numpy pytest openjd-cli
	touch $@

venv: $(VENV)/.ready
venv-lts: $(VENV_LTS)/.ready

test-53: $(VENV)/.ready
	@mkdir -p $(BLENDER_USER_RESOURCES)
	$(VENV)/bin/python -m pytest $(PYTEST_ARGS)

test-lts: $(VENV_LTS)/.ready
	@mkdir -p $(BLENDER_USER_RESOURCES)
	$(VENV_LTS)/bin/python -m pytest $(PYTEST_ARGS)

# Both lines; pytest exits non-zero on any failure and on "no tests ran" (5).
test: test-53 test-lts

demo: $(VENV)/.ready
	@mkdir -p $(BLENDER_USER_RESOURCES) out
	$(VENV)/bin/python -m relaxed_hand_addon demo

demo-lts: $(VENV_LTS)/.ready
	@mkdir -p $(BLENDER_USER_RESOURCES) out
	$(VENV_LTS)/bin/python -m relaxed_hand_addon demo

# BASELINE: the revision the bake and live figures are compared against, side by side.
BASELINE ?= HEAD
bench: $(VENV)/.ready
	@mkdir -p $(BLENDER_USER_RESOURCES) out
	$(VENV)/bin/python benchmarks/run.py --output out/bench.json
	$(VENV)/bin/python benchmarks/side_by_side.py --baseline $(BASELINE) --output out/side_by_side.json

# The sample tools' plotting (never shipped with the add-on): matplotlib and Pillow.
$(VENV)/.samples-ready: constraints.txt $(VENV)/.ready
	$(VENV)/bin/pip install -q -c constraints.txt matplotlib pillow
	touch $@

$(VENV_LTS)/.samples-ready: constraints.txt $(VENV_LTS)/.ready
	$(VENV_LTS)/bin/pip install -q -c constraints.txt matplotlib pillow
	touch $@

samples: $(VENV)/.samples-ready
	@mkdir -p $(BLENDER_USER_RESOURCES) docs
	$(VENV)/bin/python samples/build_samples.py
	$(VENV)/bin/python samples/plot_relaxed_angles.py
	$(VENV)/bin/python samples/animate_flick.py
	$(VENV)/bin/python samples/animate_pointing.py

samples-lts: $(VENV_LTS)/.samples-ready
	@mkdir -p $(BLENDER_USER_RESOURCES) docs
	$(VENV_LTS)/bin/python samples/build_samples.py
	$(VENV_LTS)/bin/python samples/plot_relaxed_angles.py
	$(VENV_LTS)/bin/python samples/animate_flick.py
	$(VENV_LTS)/bin/python samples/animate_pointing.py

# Each Python line's zips are built and validated by that line's own Blender builder.
extension: $(VENV)/.ready $(VENV_LTS)/.ready
	$(VENV_LTS)/bin/python packaging/build_extension.py --lines 3.11
	$(VENV)/bin/python packaging/build_extension.py --lines 3.13

clean:
	rm -rf out .pytest_cache .blender-user build dist
