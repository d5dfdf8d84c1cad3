"""Invalidation of numba's on-disk cache when a module's kernels call jitted code elsewhere.

numba keys the cache of a ``cache=True`` kernel on its defining file alone (the index
``<func>-<line>.pyXY.nbi`` stores a stamp of that file: a hash of its bytes in numba 0.68),
yet a kernel calling a jitted function of another module holds that function's code
inlined, so after an edit or upgrade of that module the old code is loaded again (a known
limitation, numba's "Notes on Caching"). :func:`guard`, called at the end of such a module,
collects the modules whose jitted functions its kernels can call (dispatchers in its
globals, directly or as attributes of imported modules, then theirs in turn, plus ``extra``
files), hashes the bytes of those files and of the defining file, and makes ``(numba's
stamp, digest)`` the stamp of each cached kernel defined in the module: the digest is
recorded in each index beside the cached code, and an index recorded for other dependency
sources is, to numba, stale: ignored and rewritten (a recompile) before any kernel is
loaded. Nothing is written at import; an unwritable cache directory, numba missing (no
dispatchers: nothing to do) or processes sharing the cache cost at worst a recompile (a
process running other sources writes another stamp, never loaded here); when the sources
cannot be read or numba's cache objects are not as expected, the module's kernels are
compiled in memory (caching disabled) rather than risk stale code.
"""
from __future__ import annotations

import hashlib
import logging
import types

_log = logging.getLogger(__name__)

#: prefix of the digest: a change of this scheme changes every digest
_SCHEME = b"fdi_ros.jit_cache/1\0"


def _dispatcher_type():
    try:
        from numba.core.dispatcher import Dispatcher
    except Exception:  # numba missing or broken: the plain path runs, nothing cached
        return None
    return Dispatcher


def _found(ns: dict, D) -> list:
    """Dispatchers in the namespace ``ns``: its values and the attributes of its modules."""
    out = []
    for v in list(ns.values()):
        if isinstance(v, D):
            out.append(v)
        elif isinstance(v, types.ModuleType):
            out.extend(w for w in list(vars(v).values()) if isinstance(w, D))
    return out


def _own(ns: dict, D) -> list:
    """The cached dispatchers defined in the module whose globals are ``ns``."""
    return [d for d in _found(ns, D)
            if d.py_func.__globals__ is ns and type(d._cache).__name__ != "NullCache"]


def dependencies(ns: dict, extra=()) -> list:
    """``[(name, path), …]`` whose sources the cached kernels of the module ``ns`` depend
    on: the module itself, every module defining a jitted function reachable from it
    (transitively, through the callees' globals) and the files in ``extra``; sorted by
    name, the module first."""
    D = _dispatcher_type()
    seen = {id(ns)}
    todo = [ns]
    deps = {ns["__name__"]: ns["__file__"]}
    while D is not None and todo:
        for d in _found(todo.pop(), D):
            g = d.py_func.__globals__
            deps.setdefault(g.get("__name__", d.py_func.__module__), d.py_func.__code__.co_filename)
            if id(g) not in seen:
                seen.add(id(g))
                todo.append(g)
    for p in extra:
        deps.setdefault(str(p), str(p))
    first = ns["__name__"]
    return [(first, deps.pop(first))] + sorted(deps.items())


def digest(sources) -> str:
    """sha256 (hex) of the scheme and, per ``(name, path)`` in order, the name and the
    file's bytes (each length-prefixed). Raises ``OSError`` when a file cannot be read."""
    h = hashlib.sha256(_SCHEME)
    for name, path in sources:
        with open(path, "rb") as f:
            data = f.read()
        for part in (name.encode(), data):
            h.update(len(part).to_bytes(8, "little"))
            h.update(part)
    return h.hexdigest()


def _disable(kernels) -> None:
    for d in kernels:
        try:
            d._cache.disable()
        except Exception:  # pragma: no cover - numba without disable(): drop the cache
            try:
                from numba.core.caching import NullCache
                d._cache = NullCache()
            except Exception:
                _log.warning("jit_cache: cannot disable the cache of %r", d)


def guard(ns: dict, extra=()) -> str | None:
    """Bind the on-disk cache of every ``cache=True`` kernel defined in the module whose
    globals are ``ns`` to the digest of its dependency sources (see the module doc). Call
    it after the module's last kernel definition, before any kernel runs:
    ``guard(globals())``. Returns the digest, or None (no cached kernel, or caching
    disabled because the sources could not be read). Never raises."""
    try:
        D = _dispatcher_type()
        if D is None:
            return None
        kernels = _own(ns, D)
        if not kernels:
            return None
    except Exception:  # pragma: no cover - defensive: import must not fail
        _log.debug("jit_cache: no kernels found in %s", ns.get("__name__"), exc_info=True)
        return None
    try:
        dig = digest(dependencies(ns, extra))
        todo = []
        for d in kernels:
            cf = d._cache._cache_file
            base = getattr(cf, "_fdi_base_stamp", None)
            if base is not None and cf._source_stamp == (base, dig):
                continue      # bound by an earlier call, same sources
            if d.overloads:   # compiled (or loaded) unguarded: cannot be re-checked
                raise RuntimeError(f"{d.py_func.__qualname__} compiled before jit_cache.guard")
            todo.append((cf, cf._source_stamp if base is None else base))
        for cf, base in todo:
            cf._fdi_base_stamp = base
            cf._source_stamp = (base, dig)
        return dig
    except Exception:
        _log.warning("jit_cache: cannot bind the cache of %s to its dependencies; its "
                     "kernels are compiled in memory", ns.get("__name__"), exc_info=True)
        _disable(kernels)
        return None
