"""numba's on-disk cache and jitted callees in other files (``fdi_ros.estimation.jit_cache``).

A ``cache=True`` kernel that calls a jitted function of another module holds its code; numba
keys the cache on the kernel's file alone, so an edit of the callee's module left the old
code running. Each run below is a fresh subprocess (``-B``: no stale bytecode when an edit
keeps the file's size within the same second).
"""
from __future__ import annotations

import os
import pickle
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

numba = pytest.importorskip("numba")

from fdi_ros.estimation import jit_cache  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

CALLEE = """\
from numba import njit


@njit(cache=True)
def value():
    return 1.0
"""

CALLER = """\
from numba import njit

from . import callee


@njit(cache=True)
def kernel(x):
    return callee.value() + x
{guard}"""

RUN = ("import sys; sys.path.insert(0, {path!r}); import {mod} as m; "
       "print(m.kernel(0.5), m.kernel.stats.cache_hits[m.kernel.signatures[0]])")


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(extra)
    return env


def _run(path, mod, **env):
    r = subprocess.run([sys.executable, "-B", "-c", RUN.format(path=str(path), mod=mod)],
                       capture_output=True, text=True, env=_env(**env), timeout=60)
    assert r.returncode == 0, r.stderr[-3000:]
    value, hits = r.stdout.split()
    return float(value), int(hits)


def _package(tmp_path, guarded: bool) -> Path:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "callee.py").write_text(CALLEE)
    guard = ("\nfrom fdi_ros.estimation.jit_cache import guard\n\nguard(globals())\n"
             if guarded else "")
    (pkg / "caller.py").write_text(CALLER.format(guard=guard))
    return pkg


def _edit_callee(pkg):
    f = pkg / "callee.py"
    f.write_text(f.read_text().replace("return 1.0", "return 2.0"))


def test_edit_of_callee_module_recompiles_the_caller(tmp_path):
    pkg = _package(tmp_path, guarded=True)
    assert _run(tmp_path, "pkg.caller") == (1.5, 0)      # compiled, saved
    assert _run(tmp_path, "pkg.caller") == (1.5, 1)      # loaded from the cache
    _edit_callee(pkg)
    assert _run(tmp_path, "pkg.caller") == (2.5, 0)      # the new callee: recompiled
    assert _run(tmp_path, "pkg.caller") == (2.5, 1)      # and cached again
    # an unusable NUMBA_CACHE_DIR (below a regular file): numba picks another place
    (tmp_path / "file").write_text("")
    assert _run(tmp_path, "pkg.caller", NUMBA_CACHE_DIR=str(tmp_path / "file" / "c"))[0] == 2.5


def test_without_the_guard_numba_loads_the_old_callee(tmp_path):
    """The control: what the guard fixes (numba 0.68 returns the old value)."""
    pkg = _package(tmp_path, guarded=False)
    assert _run(tmp_path, "pkg.caller") == (1.5, 0)
    _edit_callee(pkg)
    value, hits = _run(tmp_path, "pkg.caller")
    if value == 2.5:
        pytest.skip("this numba tracks changes in other files: jit_cache is redundant")
    assert (value, hits) == (1.5, 1)


def test_unreadable_dependency_disables_caching(tmp_path, monkeypatch):
    pkg = _package(tmp_path, guarded=False)
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib
    caller = importlib.import_module("pkg.caller")
    try:
        assert jit_cache.guard(vars(caller), extra=[tmp_path / "missing.py"]) is None
        assert not caller.kernel._cache._enabled
        assert caller.kernel(0.5) == 1.5
        assert not list(pkg.glob("__pycache__/caller.kernel-*"))   # nothing saved
    finally:
        for m in ("pkg.caller", "pkg.callee", "pkg"):
            sys.modules.pop(m, None)


def test_guard_is_idempotent_and_import_works_without_numba():
    from fdi_ros.estimation.backends import actuator_numba as fast

    k = fast._integrate_soft._cache._cache_file
    stamp = k._source_stamp
    assert jit_cache.guard(vars(fast)) == stamp[1] and k._source_stamp == stamp
    assert fast._integrate_soft._cache._enabled
    code = ("import sys; sys.modules['numba'] = None\n"      # import numba: ImportError
            "from fdi_ros.estimation import jit_cache\n"
            "from fdi_ros.estimation.backends import actuator_numba as fast, rotor_numba\n"
            "from fdi_ros.estimation.ekf import ParameterEKF\n"
            "from fdi_ros.tools.common import load_estimator\n"
            "assert not fast.aj.available() and not fast.available()\n"
            "assert jit_cache._dispatcher_type() is None\n"
            "assert jit_cache.guard(vars(fast)) is None\n"
            "assert type(ParameterEKF(load_estimator('ekf_nl')).backend).__name__ == 'NumpyBackend'\n"
            "print('ok')")
    r = subprocess.run([sys.executable, "-B", "-c", code], capture_output=True, text=True,
                       env=_env(), timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-3000:]


def test_fast_digest_covers_actuator_jit():
    from fdi_ros.estimation.backends import actuator_numba as fast, base, numba_kernels
    from fdi_ros.models import actuator_jit

    deps = jit_cache.dependencies(vars(fast))
    assert deps[0] == ("fdi_ros.estimation.backends.actuator_numba", fast.__file__)
    assert ("fdi_ros.models.actuator_jit", actuator_jit.__file__) in deps
    # the shared update and linear algebra, and the sub-step rule's source (compiled there)
    assert ("fdi_ros.estimation.backends.numba_kernels", numba_kernels.__file__) in deps
    assert ("fdi_ros.estimation.backends.base", base.__file__) in deps
    dig = jit_cache.digest(deps)
    kernels = jit_cache._own(vars(fast), jit_cache._dispatcher_type())
    assert fast._integrate_soft in kernels and fast.step_packed in kernels and fast.run_stream in kernels
    assert fast._soft_rhs not in kernels       # actuator_jit's: cached on its own file
    assert fast.joseph_update not in kernels   # numba_kernels': guarded there
    for d in kernels:
        stamp = d._cache._cache_file._source_stamp
        assert stamp == (d._cache._cache_file._fdi_base_stamp, dig)


def test_fast_digest_changes_with_actuator_jit_bytes(tmp_path):
    from fdi_ros.estimation.backends import actuator_numba as fast

    deps = jit_cache.dependencies(vars(fast))
    copies = []
    for name, path in deps:
        p = tmp_path / Path(path).name
        shutil.copy(path, p)
        copies.append((name, str(p)))
    assert jit_cache.digest(copies) == jit_cache.digest(deps)
    aj = tmp_path / "actuator_jit.py"
    aj.write_bytes(aj.read_bytes() + b"\n")
    assert jit_cache.digest(copies) != jit_cache.digest(deps)


FAST_RUN = textwrap.dedent("""\
    import sys
    sys.path.insert(0, {path!r})
    import numpy as np
    from fdicopy.estimation.backends import actuator_numba as fast
    from fdicopy.models.actuator import ActuatorParams
    q = fast.aj.soft_param_array(ActuatorParams())
    z = np.array([0.3, 0.01, 0.2, 0.1, 0.05, 0.04, 0.0])
    # one Euler step of length 1: z[0] + dn_f
    fast._integrate_soft(z, 0.4, 1.0, 1, False, q, np.zeros(1), np.zeros(1, np.int64), 6)
    k = fast._integrate_soft
    print(repr(float(z[0])), k.stats.cache_hits[k.signatures[0]])
""")


def _fast_run(tmp_path):
    r = subprocess.run([sys.executable, "-B", "-c", FAST_RUN.format(path=str(tmp_path))],
                       capture_output=True, text=True, env=_env(), timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    value, hits = r.stdout.split()
    return float(value), int(hits)


def test_fast_kernel_follows_an_edit_of_actuator_jit(tmp_path):
    """actuator_numba's ``_integrate_soft`` inlines ``actuator_jit.soft_rhs``: on a copy of the package
    (under another name, so the editable install does not shadow it), an edit of
    actuator_jit.py alone changes the cached kernel's result; a recorded digest that
    differs (an index written for other sources) is discarded."""
    shutil.copytree(ROOT / "fdi_ros", tmp_path / "fdicopy",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    v0, hits = _fast_run(tmp_path)
    assert hits == 0
    assert _fast_run(tmp_path) == (v0, 1)
    # a recorded digest of other dependency sources: the index is stale, recompiled
    cache = tmp_path / "fdicopy" / "estimation" / "backends" / "__pycache__"
    (index,) = cache.glob("actuator_numba._integrate_soft-*.nbi")
    with open(index, "rb") as f:
        version = pickle.load(f)
        (base, dig), overloads = pickle.loads(f.read())
    assert len(dig) == 64 and overloads
    with open(index, "wb") as f:
        pickle.dump(version, f, protocol=-1)
        f.write(pickle.dumps(((base, "0" * 64), overloads), protocol=-1))
    assert _fast_run(tmp_path) == (v0, 0)
    assert _fast_run(tmp_path) == (v0, 1)
    # an edit of actuator_jit.py only: the first derivative moves by 1, so z[0] after one
    # Euler step of length 1
    aj = tmp_path / "fdicopy" / "models" / "actuator_jit.py"
    src = aj.read_text()
    line = "    return (u0 - n_f) * rtauf, e * (1.0 - g), dn_m, dn_l, n_mN, n_l\n"
    assert src.count(line) == 1
    aj.write_text(src.replace(line, line.replace("* rtauf,", "* rtauf + 1.0,")))
    v1, hits = _fast_run(tmp_path)
    assert hits == 0 and v1 == pytest.approx(v0 + 1.0, abs=1e-12)
