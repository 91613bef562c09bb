"""Process and output-folder hygiene of ``dampc run`` / ``dampc campaign``.

* ``handle_sigterm()``: SIGTERM raises ``KeyboardInterrupt`` in the main thread, so a terminated
  run unwinds exactly like Ctrl-C (temporary folders removed, worker pools shut down);
  ``raise_if_signalled()`` raises it again where a result is committed, in case C++ code lost it.
* ``die_with_parent()``: a pool worker's initializer; on Linux ``prctl(PR_SET_PDEATHSIG,
  SIGTERM)`` makes the kernel terminate the worker when its parent dies, even by SIGKILL (no
  orphan workers of a killed ``--jobs 2`` run). A no-op elsewhere.
* ``silence_mujoco_log()``: MuJoCo's C library appends every warning to ``MUJOCO_LOG.TXT`` in the
  *working directory* unless a user warning handler is installed. The plant
  (``systems/mujoco_plant.py``) already turns any warning into a ``RuntimeError`` through the
  ``MjData.warning`` counters, so the handler only drops the text: no file outside ``--out``.
* ``clean_stale(out_dir)`` / ``replace_dir(new, final)``: result folders are built in
  ``.tmp-<name>-*`` and moved into place by ``replace_dir``: the old result is first renamed to
  ``.old-<name>-*``, the new one renamed to ``<name>``, then the old one deleted. A crash between
  the renames leaves ``.old-<name>-*`` and no ``<name>``; ``clean_stale`` (run at the next start)
  renames it back, and removes ``.tmp-*`` folders of killed runs and superseded ``.old-*``.
"""
from __future__ import annotations

import os
import shutil
import signal
import sys
import tempfile
import threading
from pathlib import Path

TMP_PREFIX = ".tmp-"
OLD_PREFIX = ".old-"


_signalled: list = []  # the signals _raise_interrupt received since handle_sigterm


def _raise_interrupt(signum, frame):  # noqa: ARG001 - signal handler signature
    _signalled.append(signum)
    raise KeyboardInterrupt(f"signal {signum}")


def handle_sigterm():
    """Treat SIGTERM like SIGINT (raise KeyboardInterrupt); only from the main thread.

    Returns the previous handler (for ``restore_sigterm``), or None off the main thread."""
    if threading.current_thread() is threading.main_thread():
        _signalled.clear()
        return signal.signal(signal.SIGTERM, _raise_interrupt)
    return None


def raise_if_signalled() -> None:
    """Raise the ``KeyboardInterrupt`` of a SIGTERM received since ``handle_sigterm`` even when
    the handler's exception was lost: raised inside C++ code, it can come back as another error
    that an optional extra catches (measured: a SIGTERM during the start of a Meshcat replay gave
    "initialization failed", a skipped replay and a complete result with exit 0). Called before a
    result is moved into place (``runner.run_scenario``)."""
    if _signalled:
        raise KeyboardInterrupt(f"signal {_signalled[-1]}")


def restore_sigterm(previous) -> None:
    if previous is not None and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, previous)


def die_with_parent() -> None:
    """Pool-worker initializer: terminate this process when its parent dies (Linux)."""
    silence_mujoco_log()
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() == 1:  # the parent died before prctl took effect
            os._exit(1)
    except (OSError, AttributeError):
        pass


def silence_mujoco_log() -> None:
    """No MUJOCO_LOG.TXT is ever written (``core/model/mjcf.py``: ``silence_warning_log``)."""
    try:
        from dampc_drake.core.model.mjcf import silence_warning_log
    except ImportError:
        return
    silence_warning_log()


def clean_stale(out_dir) -> list:
    """Recover or remove what a killed run left in ``out_dir``; returns the paths handled."""
    out_dir = Path(out_dir)
    handled = []
    if not out_dir.is_dir():
        return handled
    for p in sorted(out_dir.iterdir()):
        if p.name.startswith(OLD_PREFIX) and p.is_dir():
            name = p.name[len(OLD_PREFIX):].rsplit("-", 1)[0]
            prev = p / "previous"
            if name and prev.is_dir() and not (out_dir / name).exists():
                os.replace(prev, out_dir / name)  # crash between the two renames: put it back
            shutil.rmtree(p, ignore_errors=True)
            handled.append(p)
        elif p.name.startswith(TMP_PREFIX) and p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
            handled.append(p)
    return handled


def replace_dir(new: Path, final: Path) -> None:
    """Move the complete folder ``new`` to ``final``, keeping an existing ``final`` until then."""
    old = None
    if final.exists():
        old = Path(tempfile.mkdtemp(prefix=f"{OLD_PREFIX}{final.name}-", dir=final.parent))
        os.replace(final, old / "previous")
    try:
        os.replace(new, final)
    except OSError:
        if old is not None:  # put the previous complete result back
            os.replace(old / "previous", final)
            shutil.rmtree(old, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
