"""``fdi bench``: a thin entry point to the benchmarks, which are not part of the package.

The benchmarks (estimator throughput against FilterPy, the ROS pipeline, the Monte-Carlo
wall time; docs/PERFORMANCE.md) live in the source tree's ``bench/`` directory
(``bench/fdi_bench.py``, ``bench/pipeline_bench.py``) and need the bench extras (filterpy,
numba: ``pip install -e .[bench]``). This finds that directory (``FDI_BENCH_DIR``, else
``bench/`` beside the ``fdi_ros`` package of an editable install or checkout) and runs its
``main``; without it, or without the extras, it says so in one line (exit 2).
"""
from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

PROG = "fdi bench"


def bench_dir() -> Path | None:
    env = os.environ.get("FDI_BENCH_DIR")
    cands = [Path(env)] if env else [Path(__file__).resolve().parents[2] / "bench"]
    for c in cands:
        if (c / "fdi_bench.py").is_file():
            return c
    return None


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    d = bench_dir()
    if d is None:
        print(f"{PROG}: error: the benchmarks are not installed with the package: they live in "
              f"the source tree's bench/ (run from a checkout with an editable install, "
              f"pip install -e .[bench], or set FDI_BENCH_DIR)", file=sys.stderr)
        return 2
    missing = [m for m in ("filterpy", "numba") if importlib.util.find_spec(m) is None]
    if missing and not any(a in ("-h", "--help") for a in argv):
        print(f"{PROG}: error: the bench extras are missing ({', '.join(missing)}): "
              f"pip install -e .[bench]", file=sys.stderr)
        return 2
    spec = importlib.util.spec_from_file_location("fdi_bench", d / "fdi_bench.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("fdi_bench", mod)
    spec.loader.exec_module(mod)
    return int(mod.main(argv) or 0)


if __name__ == "__main__":
    sys.exit(main())
