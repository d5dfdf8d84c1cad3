"""Shared helpers of the offline tools: load estimator/detector YAML, validate arguments.

Every offline tool reports bad input as one line ``<prog>: error: <what is wrong>`` on
stderr with exit code 2 (:func:`fail`, :class:`ArgParser`), before it starts any long
computation: argument values are checked by the ``type=`` functions below, output paths by
:func:`check_output_file` / :func:`make_output_dir`.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from ..detection.detector import rules_from_params
from ..estimation.config import EKFConfig
from ..paramfile import config_path, load_params

#: the benchmark's data sets (ACTUATOR.md), the values ``--set`` / ``--sets`` accept
DATA_SETS = (1, 2, 3, 4)


def load_estimator(name_or_path: str) -> EKFConfig:
    """An estimator preset by name (``ekf_nl``) or a YAML path; section ``estimator``."""
    return EKFConfig.from_dict(load_params(config_path(name_or_path), "estimator"))


def load_rules(name_or_path: str):
    return rules_from_params(load_params(config_path(name_or_path), "detector"))


def check_rules(cfg: EKFConfig, rules) -> str | None:
    """Why the detector ``rules`` cannot watch the estimates of ``cfg`` (None: they can):
    each rule's ``param`` must be one of the filter's estimates,
    the model's states or an estimated parameter θ_i; a rule on any other name never sees an
    estimate and would report "NOT detected" for every bag."""
    from ..models import build_model

    states = tuple(build_model(cfg.model, cfg.plant).state_names)
    names = states + tuple(cfg.estimate)
    for r in rules:
        if r.param not in names:
            return (f"detector: {r.fault}.param: {r.param!r} is not an estimated parameter of "
                    f"estimator preset {cfg.preset!r} (estimate: {list(cfg.estimate)}; "
                    f"states: {list(states)})")
    return None


def fail(prog: str, msg: str, code: int = 2) -> int:
    print(f"{prog}: error: {' '.join(str(msg).split())}", file=sys.stderr)
    return code


def warn(prog: str, msg: str) -> None:
    print(f"{prog}: warning: {' '.join(str(msg).split())}", file=sys.stderr)


class ArgParser(argparse.ArgumentParser):
    """argparse with a one-line error (``<prog>: error: … (see --help)``, exit 2) instead of
    the usage block followed by the error."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see --help)\n")


# ----------------------------------------------------------------------------- argument types
def _num(s: str) -> float:
    try:
        return float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None


def nonneg_float(s: str) -> float:
    """A finite number >= 0 (``nan``, ``inf`` and negatives are refused)."""
    v = _num(s)
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {s!r}")
    return v


def _int(s: str) -> int:
    try:
        return int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {s!r}") from None


def nonneg_int(s: str) -> int:
    v = _int(s)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {s!r}")
    return v


def positive_int(s: str) -> int:
    v = _int(s)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {s!r}")
    return v


def data_set(s: str) -> int:
    """One of the benchmark's data sets 1–4."""
    v = _int(s)
    if v not in DATA_SETS:
        raise argparse.ArgumentTypeError(f"data set must be one of {list(DATA_SETS)}, got {s!r}")
    return v


def data_sets(s: str) -> list:
    """Comma-separated data sets, e.g. ``3,4``."""
    parts = [p.strip() for p in str(s).split(",") if p.strip()]
    if not parts:
        raise argparse.ArgumentTypeError(f"expected comma-separated data sets like 3,4, got {s!r}")
    try:
        vals = [int(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers like 3,4, got {s!r}") from None
    bad = [v for v in vals if v not in DATA_SETS]
    if bad:
        raise argparse.ArgumentTypeError(f"data sets must be in {list(DATA_SETS)}, got {bad}")
    return vals


# ----------------------------------------------------------------------------- output paths
def check_output_file(path) -> str | None:
    """Why ``path`` cannot be written as a file (None: it probably can), checked before a
    long run so that its result is not lost at the end."""
    p = Path(path)
    if p.is_dir():
        return f"{p} is a directory"
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        return f"cannot write {p}: directory {parent} does not exist"
    if not parent.is_dir():
        return f"cannot write {p}: {parent} is not a directory"
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        return f"cannot write {p}: permission denied"
    return None


def make_output_dir(path) -> str | None:
    """Create directory ``path`` (and parents); why not (None: done)."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        return f"cannot create directory {p}: a file of that name exists"
    except OSError as e:
        return f"cannot create directory {p}: {e.strerror or e}"
    if not os.access(p, os.W_OK):
        return f"cannot write into directory {p}: permission denied"
    return None


def write_text(path, text: str) -> str | None:
    """Write ``text`` to ``path``; why not (None: written)."""
    try:
        with open(path, "w") as fh:
            fh.write(text)
    except OSError as e:
        return f"cannot write {path}: {e.strerror or e}"
    return None


def parallel_map(fn, items, scheduler: str | None = None, jobs: int = 0, progress=None,
                 min_parallel: int = 4) -> list:
    """``[fn(x) for x in items]`` in order, computed on all local cores (a spawn process
    pool of ``jobs`` processes, 0 = ``os.cpu_count()``) or, with ``scheduler`` (a
    dask.distributed address such as ``tcp://host:8786``, or a ``distributed.Client``), on
    a Dask cluster. ``fn`` must be a module-level function and the items picklable; each
    item's result depends on the item only, so every way gives the same list. Fewer than
    ``min_parallel`` items (or ``jobs = 1``) run in this process: starting workers costs
    more than they save. ``progress(n)`` is called as results arrive."""
    import os
    items = list(items)
    tick = progress or (lambda n: None)
    if scheduler is not None:
        try:
            from distributed import Client, as_completed
        except ImportError:
            raise RuntimeError("--scheduler needs dask.distributed (pip install 'dask[distributed]', "
                               "extra 'dask')") from None
        own = not isinstance(scheduler, Client)
        try:
            client = Client(scheduler, timeout=10) if own else scheduler
        except (OSError, TimeoutError, ValueError) as e:
            raise RuntimeError(f"--scheduler {scheduler!r}: cannot connect to the Dask scheduler ({e})") from None
        try:
            futs = client.map(fn, items, pure=False)
            for _ in as_completed(futs):
                tick(1)
            return client.gather(futs)
        finally:
            if own:
                client.close()
    jobs = jobs or os.cpu_count() or 1
    if jobs <= 1 or len(items) < min_parallel:
        out = []
        for x in items:
            out.append(fn(x))
            tick(1)
        return out
    from multiprocessing import get_context
    out = []
    with get_context("spawn").Pool(min(jobs, len(items))) as pool:
        for r in pool.imap(fn, items):
            out.append(r)
            tick(1)
    return out
