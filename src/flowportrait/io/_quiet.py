"""Keep the C libraries' own log lines (OpenCV, FFmpeg, libpng, libjpeg, libtiff) off the terminal.

The package reports what is wrong with an input in its own one-line errors and
warnings; the decoders below it print their complaints straight to file
descriptor 2. Quiet mode (the default) therefore

- sets ``OPENCV_FFMPEG_LOGLEVEL`` (read once, when OpenCV first starts
  FFmpeg) to FFmpeg's ``AV_LOG_QUIET`` unless the user set it,
- sets OpenCV's own log level to silent, and
- redirects descriptor 2 into a scratch file while a decoder runs
  (:func:`captured_stderr`), so that the last line a library wrote can go
  into the package's message instead of onto the terminal.

``flowportrait --debug`` calls :func:`set_debug` before anything is decoded,
which leaves every stream as it is.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading

__all__ = ["set_debug", "is_debug", "captured_stderr", "apply_defaults"]

_STATE = {"debug": False, "applied": False}
_LOCK = threading.RLock()
_CAPTURE = {"depth": 0, "saved": None, "file": None}


def is_debug() -> bool:
    return _STATE["debug"]


def set_debug(debug: bool) -> None:
    """Show (``True``) or hide (``False``, the default) the libraries' own log lines."""
    _STATE["debug"] = bool(debug)
    _STATE["applied"] = False
    apply_defaults()


def apply_defaults() -> None:
    """Set the decoders' log levels for the current mode (idempotent, cheap)."""
    if _STATE["applied"]:
        return
    _STATE["applied"] = True
    if not _STATE["debug"]:
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET
    elif os.environ.get("OPENCV_FFMPEG_LOGLEVEL") == "-8":
        del os.environ["OPENCV_FFMPEG_LOGLEVEL"]
    try:
        import cv2

        lg = cv2.utils.logging
        lg.setLogLevel(lg.LOG_LEVEL_WARNING if _STATE["debug"] else lg.LOG_LEVEL_SILENT)
    except (ImportError, AttributeError):  # pragma: no cover - builds without the logging API
        pass


class captured_stderr:
    """Send descriptor 2 to a scratch file for the duration of the block.

    After the block, ``.text`` holds what the libraries wrote (empty in debug
    mode, where nothing is redirected) and ``.last_line`` its last non-empty
    line. Nested and concurrent uses share one redirection.
    """

    def __init__(self):
        self.text = ""
        self._active = False
        self._start = 0

    @property
    def last_line(self) -> str:
        lines = [ln.strip() for ln in self.text.splitlines() if ln.strip()]
        return lines[-1][:200] if lines else ""

    def __enter__(self):
        apply_defaults()
        if _STATE["debug"]:
            return self
        with _LOCK:
            try:
                if _CAPTURE["depth"] == 0:
                    try:
                        sys.stderr.flush()
                    except (AttributeError, ValueError, OSError):
                        pass
                    fh = _CAPTURE["file"]
                    if fh is None:
                        fh = _CAPTURE["file"] = tempfile.TemporaryFile()
                    fh.seek(0)
                    fh.truncate()
                    _CAPTURE["saved"] = os.dup(2)
                    os.dup2(fh.fileno(), 2)
                self._start = os.lseek(_CAPTURE["file"].fileno(), 0, os.SEEK_END)
                _CAPTURE["depth"] += 1
                self._active = True
            except OSError:  # no descriptor 2 to redirect (or none left): leave it alone
                self._active = False
        return self

    def __exit__(self, *exc):
        if not self._active:
            return False
        with _LOCK:
            fh = _CAPTURE["file"]
            try:
                end = os.lseek(fh.fileno(), 0, os.SEEK_END)
                n = min(end - self._start, 64 * 1024)
                data = os.pread(fh.fileno(), n, end - n) if n > 0 else b""
                self.text = data.decode("utf-8", "replace")
            except OSError:
                self.text = ""
            _CAPTURE["depth"] -= 1
            if _CAPTURE["depth"] == 0:
                saved = _CAPTURE["saved"]
                _CAPTURE["saved"] = None
                os.dup2(saved, 2)
                os.close(saved)
        return False
