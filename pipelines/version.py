"""Pipeline and code versions, recorded in every table and run for lineage."""

from __future__ import annotations

import copy
import functools
import hashlib
import os
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["PIPELINE_VERSION", "code_version", "environment"]

#: the packages whose versions shape the stages' floating-point results
_NUMERIC_PACKAGES = ("numpy", "scipy", "torch", "opencv-python-headless", "gtsam", "polars",
                     "pyarrow", "evo")  # fmt: skip
#: environment variables that change which kernels those packages run
_NUMERIC_VARS = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "ATEN_CPU_CAPABILITY",
                 "ONEDNN_MAX_CPU_ISA", "OPENCV_CPU_DISABLE", "OMP_NUM_THREADS",
                 "MKL_NUM_THREADS", "MKL_CBWR")  # fmt: skip
_CPU_FLAGS = ("avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile")

PIPELINE_VERSION = "0.1.0"


@functools.cache
def code_version(stage: str | None = None) -> str:
    """SHA-256 (16 hex) of the source of a stage package (or all of `pipelines` and `storage`).

    Cache keys use it, so editing a stage's code invalidates exactly that stage's results.
    """
    root = Path(__file__).resolve().parent
    dirs = [root / stage] if stage else [root, root.parent / "storage"]
    h = hashlib.sha256(PIPELINE_VERSION.encode())
    for d in dirs:
        files = [d] if d.is_file() else sorted(d.rglob("*.py"))
        for f in files:
            h.update(f.relative_to(root.parent).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _cpu() -> dict[str, Any]:
    model, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
                break
    except OSError:
        pass
    return {"model": model, "flags": [f for f in _CPU_FLAGS if f in flags]}


def environment() -> dict[str, Any]:
    """What besides the code decides a stage's floating-point results: Python, the numeric
    packages' versions, the CPU (model, its vector extensions, the kernels torch dispatches to)
    and the variables that select kernels. Two builds of one seed agree bit for bit only where
    this agrees too (docs/experiment.md), so runs record it beside :func:`code_version`.
    Read once per process; each call returns its own copy."""
    return copy.deepcopy(_environment())


@functools.cache
def _environment() -> dict[str, Any]:
    versions: dict[str, str | None] = {}
    for name in _NUMERIC_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    env: dict[str, Any] = {
        "python": platform.python_version(),
        "packages": versions,
        "cpu": _cpu(),
        "vars": {k: os.environ[k] for k in _NUMERIC_VARS if k in os.environ},
    }
    try:
        import torch

        env["torch_cpu_capability"] = str(torch.backends.cpu.get_cpu_capability())
    except ImportError:
        pass
    return env
