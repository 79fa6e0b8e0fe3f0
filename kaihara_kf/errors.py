"""The exception tree of kaihara_kf.

Every error a user can cause is a :class:`KaiharaError`; its message is one line
that says what is wrong and, where it helps, what to do next. The CLI prints
``kaihara-kf: error: <message>`` and exits with :attr:`KaiharaError.exit_code`.

::

    KaiharaError                      exit 2 unless noted
    ├── UsageError                    bad option values, missing companion files
    ├── InputError(path, line)        a motion/skeleton file that cannot be read
    │   ├── AsfError
    │   ├── AmcError
    │   ├── BvhError
    │   └── MappingError              skeleton lacks a point the features need
    ├── SceneError(path, key)         a render preset that does not validate
    ├── RenderBackendError            OpenGL/OSMesa/EGL unavailable (says what to install)
    ├── OutputError(path, detail)     an output that cannot be written (directory, read-only, disk full)
    └── NumericError(source, stage)   a stage produced non-finite or absurd values (names stage + frame)

Each class also carries ``retryable`` (can the same request succeed later with the
same input: the archive retries exactly these, the service's 5xx answers mean it). An
error that an option can fix carries that option's name from
:data:`kaihara_kf.options.OPTIONS` in ``option`` (e.g. ``"fps"``); its message is
neutral (no command-line flag, no form field), and each shell says how to set the
option in its own terms with :func:`kaihara_kf.options.describe`: the CLI appends
``(--fps)``, the service ``(fps=)``, the archive ``(--fps or 'fps = ...' in
kaihara.toml)``, and a shell that does not offer the option adds nothing. A
:class:`UsageError` about the value given for an option starts with the option's name
(``delta: must be from 0.5 to 100000, got 0``); the shells put their spelling there.

This module imports nothing.
"""

from __future__ import annotations

import signal
import threading

__all__ = [
    "KaiharaError",
    "UsageError",
    "InputError",
    "AsfError",
    "AmcError",
    "BvhError",
    "MappingError",
    "SceneError",
    "RenderBackendError",
    "OutputError",
    "NumericError",
    "full_traceback",
    "StopSignals",
    "STOP_REQUESTED",
]

#: Set when a stop signal (Ctrl-C's SIGINT, SIGTERM) reaches a command run under
#: :class:`StopSignals`. Long loops (the archive's schedule) raise ``KeyboardInterrupt``
#: when they see it: the interrupt a signal raises can land inside library code that
#: swallows it, and a stop must not be lost there (seen as a Ctrl-C'd archive run
#: that went on to the end and exited 0).
STOP_REQUESTED = threading.Event()


class KaiharaError(Exception):
    """Base of every error kaihara_kf raises on purpose."""

    exit_code = 2
    #: How the service answers it (HTTP status) and how the service and the archive
    #: label it (``outcome``): one mapping, read from the class, never re-tabulated.
    http_status = 422
    outcome = "invalid_input"
    #: Whether the same input may succeed later (the machine's side failed, not the input's).
    retryable = False

    def __init__(self, message: str, *, option: str | None = None):
        # One line, always: the CLI and the service forward it verbatim.
        super().__init__(" ".join(str(message).split()))
        #: The option (a name in ``options.OPTIONS``) that would fix this, if one would.
        self.option = option

    @property
    def message(self) -> str:
        return str(self)


class UsageError(KaiharaError):
    """The caller asked for something inconsistent (bad option, missing file)."""


class InputError(KaiharaError):
    """A file could not be read; ``path`` and ``line`` (1-based, or None) locate it."""

    outcome = "malformed_file"

    def __init__(self, path, line: int | None, detail: str, *, option: str | None = None):
        self.path = None if path is None else str(path)
        self.line = line
        self.detail = " ".join(str(detail).split())
        where = _basename(self.path) if self.path else "<input>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__(f"{where}: {self.detail}", option=option)


class AsfError(InputError):
    """Malformed Acclaim skeleton (.asf)."""


class AmcError(InputError):
    """Malformed Acclaim motion (.amc)."""


class BvhError(InputError):
    """Malformed Biovision hierarchy (.bvh)."""


class MappingError(InputError):
    """The skeleton lacks a landmark the 17 features need, or a mapping file is bad."""


class SceneError(KaiharaError):
    """A render preset (scenes/*.toml) is invalid; names the file and the key."""

    # Clients of the service name presets only, so one that fails is the server's fault.
    http_status = 500
    outcome = "scene_invalid"

    def __init__(self, path, key: str | None, detail: str, *, option: str | None = None):
        self.path = None if path is None else str(path)
        self.key = key
        where = _basename(self.path) if self.path else "<scene>"
        if key:
            where = f"{where}: key '{key}'"
        super().__init__(f"{where}: {detail}", option=option)


class RenderBackendError(KaiharaError):
    """No usable offscreen OpenGL; the message names the package to install."""

    http_status = 503
    outcome = "render_unavailable"
    retryable = True


class OutputError(KaiharaError):
    """An output file could not be written; ``path`` is the file asked for.

    ``detail`` is the operating system's reason (``No space left on device``,
    ``Permission denied``, ``is a directory``).
    """

    # The input was fine: a server or an archive run may retry once the disk is fixed.
    http_status = 500
    outcome = "unwritable_output"
    retryable = True

    def __init__(self, path: object, detail: str | OSError, *, option: str | None = None):
        self.path = str(path)
        self.detail = " ".join(str(detail).split())
        super().__init__(f"cannot write {self.path}: {self.detail}", option=option)


class NumericError(KaiharaError):
    """A pipeline stage produced values that are not finite or not physically sensible.

    ``source`` names the clip file, ``stage`` the stage (``kinematics``, ``features``,
    ``selection``), ``frame`` the first bad frame (0-based, or None).
    """

    outcome = "bad_values"

    def __init__(self, source, stage: str, frame: int | None, detail: str, *, option: str | None = None):
        self.path = None if source is None else str(source)
        self.stage = stage
        self.frame = frame
        self.detail = " ".join(str(detail).split())
        where = _basename(self.path) if self.path else "<input>"
        super().__init__(f"{where}: {stage}: {self.detail}", option=option)


def _basename(path: str) -> str:
    return path.replace("\\", "/").rsplit("/", 1)[-1]


def full_traceback(exc: BaseException) -> str:
    """The traceback of ``exc`` with every exception that led to it (``KAIHARA_KF_DEBUG=1``).

    Errors are raised ``from None`` so that users read one line; for the person
    debugging, the exception behind one is shown all the same.
    """
    import traceback

    seen: set[int] = set()
    link: BaseException | None = exc
    while link is not None and id(link) not in seen:
        seen.add(id(link))
        link.__suppress_context__ = False
        link = link.__cause__ or link.__context__
    return "".join(traceback.format_exception(exc))


class StopSignals:
    """SIGTERM stops a command as Ctrl-C does (one line, nothing half-written); remembers which came.

    Both set :data:`STOP_REQUESTED` and raise ``KeyboardInterrupt``. Ctrl-C's handler is
    taken over only where Python's own stands: a SIGINT the parent ignored (a background
    job of a shell) stays ignored. ``serve`` drains on SIGTERM itself and does not use this.
    """

    def __init__(self):
        self.signum = signal.SIGINT
        self.previous: dict = {}

    def __enter__(self) -> "StopSignals":
        STOP_REQUESTED.clear()
        try:
            self.previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, self._handler)
            if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
                self.previous[signal.SIGINT] = signal.signal(signal.SIGINT, self._handler)
        except ValueError:  # not the main thread (an embedding program): leave signals alone
            pass
        return self

    def _handler(self, signum, frame):
        self.signum = signum
        STOP_REQUESTED.set()
        raise KeyboardInterrupt

    def __exit__(self, *exc) -> None:
        for signum, previous in self.previous.items():
            signal.signal(signum, previous)
        self.previous.clear()

    @property
    def exit_code(self) -> int:
        return 128 + int(self.signum)  # 130 for SIGINT, 143 for SIGTERM, as a shell reports them
