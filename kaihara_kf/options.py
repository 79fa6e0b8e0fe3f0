"""One source for every user-facing option: its name, type, range, choices, help and who offers it.

The CLI builds its arguments from :data:`OPTIONS` (the archive's run flags
included), the service validates query and form fields and writes its OpenAPI
schema from the same table, the archive's ``kaihara.toml`` keys are its ``read``
and ``select`` options, and every shell carries one request as a
:class:`RequestOptions`. Adding an option = one :class:`Option` here (plus a
field of :class:`RequestOptions` for a read, select or render option; a test
checks the two agree).

Errors name options neutrally (``option="fps"``, see :mod:`kaihara_kf.errors`);
:func:`describe` is how a shell says them: ``--fps`` on the command line, ``fps=``
to the service, ``--fps or 'fps = ...' in kaihara.toml`` in an archive's manifest.

Ranges are numeric sense, not taste: they keep input-dependent loops bounded
(a frame rate of 1e-200 would make the score plot's tick loop endless; a δ of
1e300 overflows the Gaussian) while accepting every real capture.

This module imports nothing heavy (no numpy).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields

from .errors import UsageError

__all__ = [
    "UNITS", "UNIT_ALIASES", "UNIT_WORDS", "parse_unit",
    "UP_AXES", "LAYOUTS", "BACKENDS", "OFFERED_BACKENDS", "DEFAULT_BACKEND",
    "VIEW_PRESETS", "VIEW_PATTERN", "parse_view",
    "FPS_RANGE", "WIDTH_RANGE", "COUNT_RANGE", "METRES_PER_UNIT_RANGE",
    "MAX_ADAPTIVE_COUNT", "MAX_REQUEST_COUNT", "MAX_GHOSTS",
    "ARCHIVE_TIMEOUT_S", "ARCHIVE_MAX_BYTES", "ARCHIVE_MAX_FRAMES", "SETTINGS_FILE", "SETTINGS_GROUPS",
    "DIFF_TOLERANCE_M",
    "SERVICE_MAX_UPLOAD_BYTES", "SERVICE_MAX_FRAMES", "SERVICE_TIMEOUT_S", "SERVICE_GRACE_S",
    "SHELLS", "Option", "OPTIONS", "option", "names", "check_option", "RequestOptions",
    "spelling", "describe",
]

# --- units -------------------------------------------------------------------

#: unit word -> metres per file unit. ``cmu`` is the CMU ASF length unit
#: (inches / 0.45) that CMU's own BVH conversions keep.
UNITS: dict[str, float] = {
    "m": 1.0,
    "dm": 0.1,
    "cm": 0.01,
    "mm": 0.001,
    "in": 0.0254,
    "cmu": 0.0254 / 0.45,
}
UNIT_ALIASES: dict[str, str] = {
    "metre": "m", "metres": "m", "meter": "m", "meters": "m",
    "decimetre": "dm", "decimetres": "dm", "decimeter": "dm", "decimeters": "dm",
    "centimetre": "cm", "centimetres": "cm", "centimeter": "cm", "centimeters": "cm",
    "millimetre": "mm", "millimetres": "mm", "millimeter": "mm", "millimeters": "mm",
    "inch": "in", "inches": "in", "asf": "cmu",
}
UNIT_WORDS: dict[str, str] = {
    "m": "metres", "dm": "decimetres", "cm": "centimetres", "mm": "millimetres", "in": "inches",
    "cmu": "CMU ASF units (1/0.45 inch)",
}
#: Metres per file unit a number may give (a micrometre to a kilometre).
METRES_PER_UNIT_RANGE = (1e-6, 1e3)

_UNIT_HELP = "m, dm, cm, mm, in, cmu (CMU ASF units, 1/0.45 inch) or metres per file unit, e.g. 0.01"


def parse_unit(value, *, name: str = "unit") -> tuple[str, float]:
    """A unit word or number -> ``(label, metres per file unit)``; :class:`UsageError` otherwise.

    ``name`` starts the message: the option's name (the shells spell it), or a
    caller's own label (``mapping.toml: unit``), which then carries no option.
    """
    option = "unit" if name == "unit" else None
    if isinstance(value, bool):
        raise UsageError(f"{name} {value!r}: use {_UNIT_HELP}", option=option)
    if isinstance(value, (int, float)):
        factor = float(value)
    else:
        text = str(value).strip().lower()
        text = UNIT_ALIASES.get(text, text)
        if text in UNITS:
            return text, UNITS[text]
        try:
            factor = float(text)
        except ValueError:
            raise UsageError(f"{name} {str(value)[:40]!r}: use {_UNIT_HELP}", option=option) from None
    lo, hi = METRES_PER_UNIT_RANGE
    if not (math.isfinite(factor) and lo <= factor <= hi):
        raise UsageError(f"{name} {str(value)[:40]!r}: metres per file unit must be from {lo:g} to {hi:g}",
                         option=option)
    return f"{factor:g} m/unit", factor


# --- small vocabularies ----------------------------------------------------------

UP_AXES: tuple[str, ...] = ("y", "z")
LAYOUTS: tuple[str, ...] = ("grid", "strip", "overlay", "card")
#: Every renderer :func:`kaihara_kf.render.backend.get_renderer` makes; ``fake`` draws
#: stick figures without OpenGL (tests, machines without GL).
BACKENDS: tuple[str, ...] = ("osmesa", "egl", "fake")
#: The backends the command line offers (the OpenGL ones).
OFFERED_BACKENDS: tuple[str, ...] = tuple(b for b in BACKENDS if b != "fake")
DEFAULT_BACKEND = "osmesa"

#: Frames per second a clip may have (film at 1 fps to high-speed capture).
FPS_RANGE = (1.0, 10_000.0)
#: δ and γ, in frames.
WIDTH_RANGE = (0.5, 100_000.0)
#: Keyframe counts.
COUNT_RANGE = (1, 10_000)
#: The most keyframes the *adaptive* count picks (``selection.MAX_COUNT``): a sheet stays readable.
MAX_ADAPTIVE_COUNT = 24
#: The most keyframes one *service request* may ask for: a sheet of more poses is unreadable
#: and slow (the option's range allows more for the command line; the service narrows it).
MAX_REQUEST_COUNT = 64
#: Most ghosts (faded in-between poses) per tile or overlay gap.
MAX_GHOSTS = 8

#: An archive run's defaults: per-clip time limit, largest file read, longest clip.
ARCHIVE_TIMEOUT_S = 600.0  # a long capture takes seconds, not minutes
ARCHIVE_MAX_BYTES = 256 * 1024 * 1024
ARCHIVE_MAX_FRAMES = 1_000_000  # about 2.3 hours at 120 fps; memory grows with it
#: A service instance's defaults: largest upload, longest clip, per-request time limit, and
#: how long requests in flight may take to finish on SIGTERM.
SERVICE_MAX_UPLOAD_BYTES = 50 * 1024 * 1024
SERVICE_MAX_FRAMES = 100_000
SERVICE_TIMEOUT_S = 120.0
SERVICE_GRACE_S = 30.0
#: ``diff``: the largest deviation that is still the same motion (metres).
DIFF_TOLERANCE_M = 0.01
#: The archive's per-folder settings file, and the option groups it may set.
SETTINGS_FILE = "kaihara.toml"
SETTINGS_GROUPS: tuple[str, ...] = ("read", "select")


# --- the view grammar (the one parser: the renderer's camera and the service use it) ------

VIEW_PRESETS: tuple[str, ...] = ("auto", "front", "side", "top")
_NUMBER = r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?"
#: A view as text (after ``strip().lower()``): a preset, or ``AZ,EL`` in degrees.
VIEW_PATTERN = rf"^(?:{'|'.join(VIEW_PRESETS)}|{_NUMBER}\s*,\s*{_NUMBER})$"
_VIEW_RE = re.compile(VIEW_PATTERN)


def parse_view(text) -> tuple[str, float | None, float | None]:
    """``'auto'|'front'|'side'|'top'|'AZ,EL'`` → ``(mode, az, el)``; :class:`UsageError` otherwise.

    ``mode`` is the preset, or ``'fixed'`` for ``AZ,EL`` (elevation from -90 to 90).
    """
    s = str(text).strip().lower()
    if s in VIEW_PRESETS:
        return s, None, None
    if not _VIEW_RE.match(s):
        raise UsageError(f"view: expected auto, front, side, top or AZ,EL in degrees (e.g. 90,15), "
                         f"got '{str(text)[:40]}'", option="view")
    az, el = (float(p) for p in s.split(","))
    if not (math.isfinite(az) and math.isfinite(el) and -90.0 <= el <= 90.0):
        raise UsageError(f"view: elevation must be between -90 and 90 degrees, got '{str(text)[:40]}'",
                         option="view")
    return "fixed", az, el


# --- the option table --------------------------------------------------------------

#: Who offers options: the command line, the archive (its flags, and ``kaihara.toml``
#: for the read and select options), the HTTP service (query and form fields).
SHELLS: tuple[str, ...] = ("cli", "archive", "service")
_CLI_ONLY = ("cli", "archive")  # the archive is a command: its flags are command-line flags


@dataclass(frozen=True)
class Option:
    """One user-facing option.

    name : the Python keyword and service field (``delta``); the CLI flag is :attr:`flag`.
    kind : 'int' | 'float' | 'str' | 'choice' | 'unit' | 'path' | 'bool'
    group : 'read' | 'select' | 'render' — which stage takes it — or 'run' (how an
        archive run goes: workers, limits), 'diff' (how two versions are compared) or
        'search' (querying an archive's output).
    help : one line; ``{default}`` in it is filled from ``default`` (``{default:g}``
        and the like work), so help never restates a constant.
    choices : allowed values for 'choice' (a callable returning them, for lazy tables).
    minimum, maximum : inclusive range for 'int' and 'float' (either may be None).
    shells : which of :data:`SHELLS` offer it.
    """

    name: str
    kind: str
    group: str
    help: str
    metavar: str | None = None
    choices: tuple[str, ...] | Callable[[], Iterable[str]] | None = None  # a callable: looked up when asked
    minimum: float | None = None
    maximum: float | None = None
    default: object = None
    shells: tuple[str, ...] = SHELLS

    def allowed(self) -> tuple[str, ...] | None:
        c = self.choices
        return tuple(c() if callable(c) else c) if c is not None else None

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    def help_text(self) -> str:
        return self.help.format(default=self.default)


def _tags() -> tuple[str, ...]:
    from .content.tags import TAG_NAMES  # lazily: numpy behind it

    return TAG_NAMES


def _methods() -> tuple[str, ...]:
    from .selection import METHODS  # lazily: the selection imports this module (its count cap)

    return METHODS


OPTIONS: tuple[Option, ...] = (
    Option("skeleton", "path", "read", "skeleton file, for a format that needs one (default: found beside the "
           "motion, e.g. SS.asf beside SS_TT.amc)", "FILE", shells=_CLI_ONLY),
    Option("fps", "float", "read", "frame rate (AMC default 120)", "HZ", minimum=FPS_RANGE[0], maximum=FPS_RANGE[1]),
    Option("unit", "unit", "read", f"length unit: {_UNIT_HELP} (default: guessed)", "UNIT"),
    Option("up", "choice", "read", "up axis (default: detected)", choices=UP_AXES),
    Option("mapping", "path", "read", "TOML landmark mapping file for joint names it cannot resolve "
           "(default: none, the landmarks found from names and shape)", "TOML",
           shells=_CLI_ONLY),
    Option("method", "choice", "select", "keyframe selection method (default logical)", choices=_methods),
    Option("count", "int", "select", "number of keyframes (default: adaptive)", "N",
           minimum=COUNT_RANGE[0], maximum=COUNT_RANGE[1]),
    Option("delta", "float", "select", "smoothing width δ in frames, for the kaihara method "
           "(default: 0.15 s of frames)", "F",
           minimum=WIDTH_RANGE[0], maximum=WIDTH_RANGE[1]),
    Option("gamma", "float", "select", "pull-back width γ in frames, for the kaihara method "
           "(default: 0.1 s of frames)", "F",
           minimum=WIDTH_RANGE[0], maximum=WIDTH_RANGE[1]),
    Option("scene", "str", "render", "render preset: a name in scenes/ (default, thumbnail, card, ...) "
           "or a .toml file", "NAME|PATH", default="default"),
    Option("layout", "choice", "render", "grid: keyframes above evenly spaced frames; strip: one or two rows; "
           "overlay: one image along the path of travel; card: the 6 most important poses "
           "(default: the scene's)", choices=LAYOUTS, shells=("cli", "service")),
    Option("view", "str", "render", "camera: auto (chosen from the motion), front, side, top or "
           "azimuth,elevation in degrees (default auto)", "auto|front|side|top|AZ,EL", default="auto", shells=("cli", "service")),
    Option("backend", "choice", "render", f"offscreen OpenGL (default {DEFAULT_BACKEND})", choices=OFFERED_BACKENDS,
           shells=_CLI_ONLY),
    # How an archive run goes (flags of `archive`, not kaihara.toml keys).
    Option("workers", "int", "run", "local worker processes (default: one per core)", "N", minimum=1,
           shells=_CLI_ONLY),
    Option("scheduler", "str", "run", "existing Dask scheduler, e.g. tcp://127.0.0.1:8786 "
           "(default: a cluster of local worker processes)", "ADDRESS",
           shells=_CLI_ONLY),
    Option("timeout", "float", "run", "per-clip time limit in seconds; past it the clip fails alone "
           "(default {default:g})", "S", minimum=1e-3, default=ARCHIVE_TIMEOUT_S, shells=_CLI_ONLY),
    Option("max_mb", "float", "run", "largest motion or skeleton file read, in MB (default {default:g})", "MB",
           minimum=1e-6, default=ARCHIVE_MAX_BYTES / (1024 * 1024), shells=_CLI_ONLY),
    Option("max_frames", "int", "run", "most frames a clip may have, checked while reading (default {default:,})",
           "N", minimum=1, default=ARCHIVE_MAX_FRAMES, shells=_CLI_ONLY),
    # Motion cues (kaihara_kf.render.cues): None takes the scene's [motion] table.
    Option("trails", "bool", "render", "draw the paths of the hands and feet since the previous keyframe, and the "
           "root's path on the floor (default: the scene's, which draws them in the overlay and card layouts)",
           shells=("cli", "service")),
    Option("ghosts", "int", "render", "faded in-between poses per tile, or per gap in the overlay (default: the "
           "scene's, 0)", "N", minimum=0, maximum=MAX_GHOSTS, shells=("cli", "service")),
    # How `diff` compares two versions of a motion.
    Option("tolerance", "float", "diff", "largest joint deviation, in metres, that is still the same motion "
           "(default {default:g})", "M", minimum=1e-6, maximum=100.0, default=DIFF_TOLERANCE_M, shells=("cli",)),
    Option("base", "str", "diff", "compare each clip with its version in this folder or git revision "
           "(git cat-file: no network; default: none, the two files given)", "DIR|REV", shells=("cli",)),
    # Searching an archive's output (`search`).
    Option("like", "str", "search", "a clip of the archive: its path under the archived folder "
           "(e.g. subjects/02/02_01.amc) or its name when only one clip has it (default: none, list by tags)",
           "CLIP", shells=("cli",)),
    Option("tag", "choice", "search", "keep clips that have this tag (repeat for several: all must hold; "
           "default: any)",
           choices=_tags, shells=("cli",)),
    # SRC and OUT as URLs of object storage (s3://...): fsspec's options, repeatable, never shown.
    Option("storage_option", "str", "run", "an fsspec storage option for SRC and OUT URLs, e.g. "
           "endpoint_url=http://127.0.0.1:9000 or client_kwargs.region_name=eu-west-1 (repeatable; "
           "credentials are better left to the environment or the store's config files; default: none)", "KEY=VALUE",
           shells=_CLI_ONLY),
)

_BY_NAME = {o.name: o for o in OPTIONS}


def option(name: str) -> Option:
    return _BY_NAME[name]


def names(*groups: str) -> tuple[str, ...]:
    """The names of the options of ``groups``, in table order."""
    return tuple(o.name for o in OPTIONS if o.group in groups)


def check_option(name: str, value, *, label: str | None = None):
    """Convert and range-check one option value (text or Python); ``None`` passes through.

    The message is one line saying what is allowed, starting with the option's name
    (which the shells spell their way, see :func:`describe`) and carrying
    ``option=name``. A caller that names the option its own way passes ``label``
    (``sub/kaihara.toml: fps``); that message starts with the label and carries no
    option, since it already says where to fix it.
    """
    if value is None:
        return None
    opt = _BY_NAME[name]
    err = _Raiser(label or name, None if label else name)
    text = value if isinstance(value, str) else None
    v: int | float | str | None
    if opt.kind == "int":
        try:
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError
            v = int(value.strip()) if text is not None else int(value)
        except (ValueError, TypeError, OverflowError):
            raise err(f"expected a whole number, got '{str(value)[:40]}'") from None
        return _in_range(opt, err, v)
    if opt.kind == "float":
        try:
            if isinstance(value, bool):
                raise ValueError
            v = float(value)
        except (ValueError, TypeError, OverflowError):
            raise err(f"expected a number, got '{str(value)[:40]}'") from None
        if not math.isfinite(v):
            raise err(f"must be a finite number, got '{str(value)[:40]}'")
        return _in_range(opt, err, v)
    if opt.kind == "choice":
        allowed = opt.allowed() or ()
        v = str(value).strip().lower()
        if v not in allowed:
            raise err(f"'{str(value)[:40]}' is not one of {', '.join(allowed)}")
        return v
    if opt.kind == "unit":
        parse_unit(value, name=label or name)
        return value
    if opt.kind == "bool":
        v = _BOOLS.get(str(value).strip().lower()) if not isinstance(value, bool) else value
        if v is None:
            raise err(f"expected true or false, got '{str(value)[:40]}'")
        return v
    return str(value)


@dataclass(frozen=True)
class _Raiser:
    label: str
    option: str | None

    def __call__(self, detail: str) -> UsageError:
        return UsageError(f"{self.label}: {detail}", option=self.option)


_BOOLS = {"true": True, "1": True, "yes": True, "on": True, "false": False, "0": False, "no": False, "off": False}


def _in_range(opt: Option, err: _Raiser, v):
    lo, hi = opt.minimum, opt.maximum
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        if hi is None:
            raise err(f"must be at least {lo:g}, got {v:g}")
        if lo is None:
            raise err(f"must be at most {hi:g}, got {v:g}")
        raise err(f"must be from {lo:g} to {hi:g}, got {v:g}")
    return v


# --- one request ---------------------------------------------------------------------


@dataclass(frozen=True)
class RequestOptions:
    """The read, select and render options of one request, as every shell carries them.

    One field per ``read``/``select``/``render`` option of :data:`OPTIONS` (a test
    checks they agree); ``None`` means "the file's own value, or the library's default".
    ``skeleton`` is a path on the command line; the archive and the service send the
    skeleton's bytes beside the motion instead and leave it None. ``mapping`` is an
    absolute path in the archive.
    """

    skeleton: str | None = None
    fps: float | None = None
    unit: str | float | None = None
    up: str | None = None
    mapping: str | None = None
    method: str | None = None
    count: int | None = None
    delta: float | None = None
    gamma: float | None = None
    scene: str | None = None
    layout: str | None = None
    view: str | None = None
    backend: str | None = None
    trails: bool | None = None
    ghosts: int | None = None

    @classmethod
    def checked(cls, values: dict | None = None, **more) -> "RequestOptions":
        """Options from ``{name: value}`` (text or Python), each through :func:`check_option`."""
        given = {**(values or {}), **more}
        unknown = sorted(set(given) - {f.name for f in fields(cls)})
        if unknown:
            raise UsageError(f"unknown option(s) {', '.join(unknown)}; known: {', '.join(f.name for f in fields(cls))}")
        return cls(**{k: check_option(k, v) for k, v in given.items()})

    def of(self, *groups: str, skip: tuple[str, ...] = ()) -> dict:
        """``{name: value}`` of the options of ``groups`` (keywords for the pipeline's calls).

        A render option left None takes its table default (``scene='default'``,
        ``view='auto'``), as the pipeline's render calls expect.
        """
        out = {}
        for name in names(*groups):
            if name in skip:
                continue
            value = getattr(self, name)
            out[name] = _BY_NAME[name].default if value is None and _BY_NAME[name].group == "render" else value
        return out

    def to_dict(self) -> dict:
        """The options that are set (for the archive's manifest and hash)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}


# --- how a shell says an option --------------------------------------------------------


def spelling(name: str, shell: str) -> str | None:
    """How ``shell`` (one of :data:`SHELLS`) sets option ``name``; None where it does not offer it.

    ``cli``: ``--fps``; ``service``: ``fps=`` (a query or form field); ``archive``:
    ``--fps``, and for the options a ``kaihara.toml`` may set, ``or 'fps = ...' in kaihara.toml``.
    """
    opt = _BY_NAME.get(name)
    if opt is None or shell not in opt.shells:
        return None
    if shell == "service":
        return f"{name}="
    if shell == "archive" and opt.group in SETTINGS_GROUPS:
        return f"{opt.flag} or '{name} = ...' in {SETTINGS_FILE}"
    return opt.flag


def describe(exc: BaseException, shell: str) -> str:
    """An error's message as ``shell`` shows it: the option that fixes it in that shell's terms.

    A :class:`UsageError` whose message starts with its option's name is about the
    value given (``delta: must be from 0.5 to 100000``): the name becomes the shell's
    (``--delta: ...``). Any other error that names an option gets how to set it
    appended (``...; give the frame rate (--fps)``). A shell that does not offer the
    option shows the neutral message.
    """
    text = str(exc)
    name = getattr(exc, "option", None)
    how = spelling(name, shell) if name else None
    if how is None or name is None:
        return text
    if isinstance(exc, UsageError) and text.startswith(name) and text[len(name):len(name) + 1] in (":", " "):
        label = name if shell == "service" else _BY_NAME[name].flag
        return label + text[len(name):]
    return f"{text} ({how})"


def positive_int(text: str) -> int:
    """An argparse ``type=`` for a count of at least 1 (flags outside :data:`OPTIONS`: workers, limits)."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got '{text[:40]}'") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value
