"""A start-up notice for slow first starts: numba compiling the EKF kernels on a cold cache.

On a cold numba cache the first ``fdi eval`` or node start spends tens of seconds to
minutes compiling, with nothing on the screen. :func:`compile_notice` wraps such a start:
if it has not finished after ``after`` seconds (2 s) it prints one line saying that numba is
probably compiling (and that ``fdi warm`` does it ahead), then a progress line every
``every`` seconds, and the time it took at the end (or when the ``finish`` it yields is
called: the first result of a longer run). Nothing is printed for a fast start or
when numba is not installed.
"""
from __future__ import annotations

import sys
import threading
import time
from contextlib import contextmanager


@contextmanager
def compile_notice(prog: str, after: float = 2.0, every: float = 15.0, stream=None):
    try:
        import numba  # noqa: F401
    except ImportError:
        yield lambda: None
        return
    stream = stream or sys.stderr
    t0 = time.monotonic()
    done = threading.Event()
    said = []

    def watch():
        if done.wait(after):
            return
        said.append(True)
        print(f"{prog}: starting takes longer than {after:g} s: numba is compiling the EKF "
              f"kernels on first use (once, cached afterwards; 'fdi warm' does it ahead) ...",
              file=stream, flush=True)
        while not done.wait(every):
            print(f"{prog}: still compiling ({time.monotonic() - t0:.0f} s)", file=stream, flush=True)

    def finish():
        if done.is_set():
            return
        done.set()
        th.join(1.0)
        if said:
            print(f"{prog}: ready after {time.monotonic() - t0:.0f} s", file=stream, flush=True)

    th = threading.Thread(target=watch, daemon=True, name="compile_notice")
    th.start()
    try:
        yield finish       # call it when the start is over (the first result), if before the end
    finally:
        finish()
