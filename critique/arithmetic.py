"""The floating-point kernels every result is computed with: the same on every x86-64 CPU.

A fit's last digits depend on the kernels that OpenBLAS and numpy pick for the CPU
they run on: OpenBLAS's dot products and matrix products (which L-BFGS-B and the
objectives call) sum in another order with AVX-512 than with AVX2, and numpy has
AVX-512 versions of ``exp``, ``log`` and its sorts. L-BFGS-B amplifies those last
digits: the same seed on two CPUs gave the same first critique collection and a
different second one (other labels, another policy), and from there other tables.

So the package runs on one set of kernels wherever it can: OpenBLAS's ``Haswell``
kernels (AVX2 and FMA, which every x86-64 CPU of the last ten years has) and numpy
without its AVX-512 dispatch targets. These are two environment variables
(:data:`PINNED`) that the libraries read once, when they are loaded:

* ``import critique`` sets them for its own process and its children (:func:`pin`)
  unless they are already set; when numpy was imported first, its kernels are already
  chosen and only the children (the workers of ``critique.runner``) get the pins;
* the notebook kernels of ``python -m critique.reproduce`` and the Jupyter kernel
  ``critique`` that ``make install`` registers (:func:`install_kernel`) start with them.

A variable the caller has set, even to an empty string, is left alone: set
``OPENBLAS_CORETYPE`` and ``NPY_DISABLE_CPU_FEATURES`` yourself to run on other kernels.
Every table's provenance records the kernels it was computed with
(:func:`critique.tables.machine`). Not on x86-64 (an ARM machine), nothing is pinned.
"""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import Mapping, MutableMapping

PINNED: dict[str, str] = {
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
}
"""The environment variables that choose the kernels, and their pinned values (numpy 2.x
names numpy's AVX-512 dispatch targets ``X86_V4``, ``AVX512_ICL`` and ``AVX512_SPR``)."""


def applies(machine: str | None = None) -> bool:
    """Whether the pins apply on ``machine`` (default: this one's ``platform.machine()``)."""
    return (platform.machine() if machine is None else machine).lower() in ("x86_64", "amd64")


def pin(environ: MutableMapping[str, str] | None = None) -> None:
    """Set each variable of :data:`PINNED` that ``environ`` (default ``os.environ``) does
    not set, where the pins apply. Called by ``import critique``."""
    target = os.environ if environ is None else environ
    if applies():
        for name, value in PINNED.items():
            target.setdefault(name, value)


def pinned(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """A copy of ``environ`` (default ``os.environ``) with the pins of :func:`pin`."""
    out = dict(os.environ if environ is None else environ)
    pin(out)
    return out


def install_kernel(name: str = "critique", display_name: str = "Python (critique)") -> str:
    """Register this environment's Jupyter kernel ``name`` (under ``sys.prefix``) so that
    it starts with the pinned kernels; returns the folder of its kernel spec."""
    from ipykernel.kernelspec import install

    return install(kernel_name=name, display_name=display_name, prefix=sys.prefix,
                   env=pinned({}))
