"""The pinned floating-point kernels (critique.arithmetic)."""

import json
import os
import subprocess
import sys

import pytest

from critique import arithmetic
from critique.arithmetic import PINNED, pin, pinned


@pytest.fixture
def x86(monkeypatch):
    monkeypatch.setattr(arithmetic.platform, "machine", lambda: "x86_64")


def test_pinned_adds_each_variable_the_caller_does_not_set(x86):
    assert pinned({"X": "1"}) == {"X": "1", **PINNED}
    own = {"OPENBLAS_CORETYPE": "SkylakeX", "NPY_DISABLE_CPU_FEATURES": ""}
    assert pinned(own) == own


def test_nothing_is_pinned_off_x86_64(monkeypatch):
    monkeypatch.setattr(arithmetic.platform, "machine", lambda: "aarch64")
    assert pinned({"X": "1"}) == {"X": "1"}
    assert not arithmetic.applies() and arithmetic.applies("AMD64")


def test_pin_sets_only_what_is_missing(x86):
    env = {"OPENBLAS_CORETYPE": "Zen"}
    pin(env)
    assert env == {"OPENBLAS_CORETYPE": "Zen",
                   "NPY_DISABLE_CPU_FEATURES": PINNED["NPY_DISABLE_CPU_FEATURES"]}


_PROBE = """
import critique, numpy, scipy.optimize, json, os
from critique.arithmetic import PINNED
from critique.tables import machine
m = machine()
features = numpy._core._multiarray_umath.__cpu_features__
print(json.dumps({"blas": m["blas"], "v4": features.get("X86_V4"), "v3": features.get("X86_V3"),
                  "env": {k: os.environ.get(k) for k in PINNED}}))
"""


@pytest.mark.skipif(not arithmetic.applies(), reason="the pins apply on x86-64 only")
def test_import_critique_runs_numpy_and_scipy_on_the_pinned_kernels():
    env = {k: v for k, v in os.environ.items() if k not in PINNED}
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                         text=True, check=True)
    found = json.loads(out.stdout)
    assert found["env"] == PINNED
    assert found["blas"] == ["openblas Haswell"]  # numpy's OpenBLAS and scipy's
    assert not found["v4"]  # numpy's AVX-512 targets are off, on a CPU that has them too
