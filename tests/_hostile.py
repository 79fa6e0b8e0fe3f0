"""Hostile variants of real motion files, and the rule for a clean answer to one.

Used by ``tests/test_hostile.py`` (hypothesis draws the seeds, derandomised) and
``benchmarks/bench_hostile.py`` (a fixed seed list). Every variant starts from a
real file: CMU clips from ``../shared`` when present, the bundled ``assets/``
sample always.

A clean answer is either exit 2 with nothing on stdout and exactly one stderr line
``kaihara-kf: error: ...``, or exit 0 with a result that looks right (keyframes
sorted, unique, inside the clip; finite numbers; stderr only warning lines) — and no
numpy ``RuntimeWarning`` either way.

The second family is hostile *paths* (``tests/test_paths_hostile.py``): /dev/zero, a
FIFO, a folder and an oversized file for every path option of ``options.OPTIONS``, each
to be refused at once in one line naming what the path is (:func:`path_verdict`).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import random
import re
import resource
import signal
import subprocess
import sys
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

#: Mutation kinds. ``count`` (huge frame/channel counts) may ask for a lot of memory,
#: so it runs in a child with an address-space limit, never in the test process.
MUTATIONS = ("truncate", "flip", "dup_line", "del_line", "number", "eol", "count")
IN_PROCESS = tuple(m for m in MUTATIONS if m != "count")

EXTREMES = (b"1e300", b"-1e300", b"1e308", b"1.8e308", b"1e-300", b"-0", b"0", b"nan", b"-nan", b"inf",
            b"-inf", b"1e400", b"99999999999999999999999", b"-1", b"1e19", b"0x10", b"1_000", b"")
HUGE = (10**6, 10**9, 2**31, 2**63, 10**12, 10**30)
_NUMBER = re.compile(rb"(?<![\w.])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?(?![\w.])")


@dataclass(frozen=True)
class Source:
    """A real clip: ``files`` {file name: bytes} written side by side; ``motion`` is the one to open."""

    label: str
    files: dict
    motion: str


def sources(cmu: Path | None = None, cmu_bvh: Path | None = None) -> list[Source]:
    """The originals: the bundled walk, plus short CMU ASF/AMC clips and one BVH when present."""
    assets = REPO / "assets"
    out = [Source("assets/sample_01", {"sample.asf": (assets / "sample.asf").read_bytes(),
                                       "sample_01.amc": (assets / "sample_01.amc").read_bytes()}, "sample_01.amc")]
    if cmu is not None and cmu.is_dir():
        for trial in ("09_06", "16_35"):  # two of the shortest trials (141-161 frames)
            subject = trial.split("_")[0]
            out.append(Source(f"cmu/{trial}", {f"{subject}.asf": (cmu / f"{subject}.asf").read_bytes(),
                                               f"{trial}.amc": (cmu / f"{trial}.amc").read_bytes()}, f"{trial}.amc"))
    if cmu_bvh is not None and (cmu_bvh / "16_15.bvh").is_file():
        out.append(Source("cmu-bvh/16_15", {"16_15.bvh": (cmu_bvh / "16_15.bvh").read_bytes()}, "16_15.bvh"))
    return out


def _lines(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True) or [data]


def mutate(data: bytes, kind: str, rng: random.Random) -> bytes:
    """One hostile variant of ``data``."""
    if not data:
        return data
    if kind == "truncate":
        return data[:rng.randrange(len(data))]
    if kind == "flip":
        buf = bytearray(data)
        for _ in range(rng.randint(1, 8)):
            buf[rng.randrange(len(buf))] = rng.randrange(256)
        return bytes(buf)
    if kind in ("dup_line", "del_line"):
        lines = _lines(data)
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(len(lines))
            if kind == "dup_line":
                lines.insert(i, lines[i] * rng.choice((1, 1, 2, 50)))
            elif len(lines) > 1:
                del lines[i]
        return b"".join(lines)
    if kind == "number":
        spans = [m.span() for m in _NUMBER.finditer(data)]
        if not spans:
            return data
        # Early numbers are headers and skeleton fields; keep some of those in the draw.
        picks = sorted({rng.choice(spans) if rng.random() < 0.6 else spans[rng.randrange(min(len(spans), 200))]
                        for _ in range(rng.randint(1, 3))}, reverse=True)
        buf = bytearray(data)
        for a, b in picks:
            buf[a:b] = rng.choice(EXTREMES)
        return bytes(buf)
    if kind == "eol":
        choice = rng.randrange(4)
        if choice == 0:
            return data.replace(b"\r\n", b"\n").replace(b"\n", b"\r")  # CR only
        if choice == 1:
            return b"\xef\xbb\xbf" + data  # UTF-8 BOM
        if choice == 2:
            i = rng.randrange(len(data))
            return data[:i] + b"\x00" * rng.randint(1, 64) + data[i:]
        return data.replace(b" ", b"\t")
    if kind == "count":
        # The numbers that size things: BVH "Frames:" and CHANNELS, AMC frame numbers, ASF dof/limits.
        pattern = rng.choice((rb"(Frames:\s*)(\d+)", rb"(CHANNELS\s+)(\d+)", rb"(\n)(\d+)(?=\r?\n)",
                              rb"(length\s+)(\S+)", rb"(Frame Time:\s*)(\S+)"))
        matches = list(re.finditer(pattern, data))
        if not matches:
            return mutate(data, "number", rng)
        m = rng.choice(matches)
        return data[:m.start(2)] + str(rng.choice(HUGE)).encode() + data[m.end(2):]
    raise ValueError(kind)


def variant(source: Source, kind: str, seed: int) -> tuple[dict, str]:
    """``(files, mutated file name)``: one file of ``source`` mutated by ``kind`` with ``seed``."""
    rng = random.Random(seed)
    name = rng.choice(sorted(source.files))
    files = dict(source.files)
    files[name] = mutate(files[name], kind, rng)
    return files, name


def write(files: dict, folder: Path) -> None:
    for name, data in files.items():
        (folder / name).write_bytes(data)


# --- running one case ----------------------------------------------------------------------


class Hang(Exception):
    """The in-process run passed its wall-clock bound."""


def _alarm(signum, frame):
    raise Hang()


def run_in_process(argv: list[str], timeout_s: float = 30.0) -> tuple[int, str, list[str], list[str]]:
    """``kaihara_kf.cli.main(argv)`` here: ``(status, stdout, stderr lines, RuntimeWarnings)``."""
    from kaihara_kf.cli import main

    out, err = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout_s)
    try:
        with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stdout(out), \
                contextlib.redirect_stderr(err):
            warnings.simplefilter("always")
            code = main(argv)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    numpy_warnings = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    return code, out.getvalue(), err.getvalue().splitlines(), numpy_warnings


_CHILD = """
import resource, sys
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
from kaihara_kf.cli import main
sys.exit(main(sys.argv[2:]))
"""


def run_child(argv: list[str], *, timeout_s: float = 60.0, memory_bytes: int = 2 << 30) -> tuple[int, str, list[str]]:
    """``kaihara-kf ARGV`` in a child limited to ``memory_bytes`` of address space."""
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    env["PYTHONWARNINGS"] = "always::RuntimeWarning"  # a leaked numpy warning shows up on stderr
    try:
        proc = subprocess.run([sys.executable, "-c", _CHILD, str(memory_bytes), *argv], capture_output=True,
                              text=True, timeout=timeout_s, env=env, cwd=REPO)
    except subprocess.TimeoutExpired:
        return -1, "", [f"hung: no answer in {timeout_s:g} s"]
    return proc.returncode, proc.stdout, proc.stderr.splitlines()


def verdict(code: int, stdout: str, err: list[str], numpy_warnings=()) -> str | None:
    """``None`` for a clean answer, else what was wrong (one line)."""
    if numpy_warnings:
        return f"numpy warning: {numpy_warnings[0]}"
    if any("Traceback" in line or "Warning:" in line for line in err):
        return f"traceback or raw warning on stderr: {err[-1] if err else ''}"
    if code == 2:
        if stdout:
            return "exit 2 with output on stdout"
        if len(err) != 1 or not err[0].startswith("kaihara-kf: error: "):
            return f"exit 2 with {len(err)} stderr lines: {err[:2]}"
        return None
    if code != 0:
        return f"exit {code}: {err[-1] if err else ''}"
    if any(not line.startswith("kaihara-kf: warning: ") for line in err):
        return f"exit 0 with a stderr line that is not a warning: {err}"
    try:
        report = json.loads(stdout)
    except ValueError:
        return "exit 0 without one JSON object on stdout"
    frames, fps, ks = report.get("frames"), report.get("fps"), report.get("keyframes")
    if not (isinstance(frames, int) and frames >= 1 and isinstance(fps, float) and 1.0 <= fps <= 10_000.0):
        return f"exit 0 with frames={frames!r} fps={fps!r}"
    if not ks or ks != sorted(set(ks)) or ks[0] < 0 or ks[-1] >= frames:
        return f"exit 0 with keyframes {ks} for {frames} frames"
    if not all(math.isfinite(t) for t in report.get("times_s", [])):
        return "exit 0 with non-finite times"
    if not math.isfinite(report.get("ground_m", float("nan"))):
        return "exit 0 with a non-finite ground height"
    return None


def try_variant(source: Source, kind: str, seed: int, *, child: bool = False) -> str | None:
    """Write one variant to a temporary folder, run ``select --json`` on it, return :func:`verdict`."""
    files, _ = variant(source, kind, seed)
    with tempfile.TemporaryDirectory(prefix="kaihara-hostile-") as tmp:
        write(files, Path(tmp))
        argv = ["select", str(Path(tmp) / source.motion), "--json"]
        if child:
            return verdict(*run_child(argv))
        try:
            return verdict(*run_in_process(argv))
        except Hang:
            return "hung: no answer in 30 s"


def peak_rss_children_mb() -> float:
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0


# --- hostile paths: every path an option takes (issue 30) ----------------------------------
#
# A path option's value can name something that is not a file of its kind: a device that
# never ends (/dev/zero), a FIFO nobody writes (an open would wait forever), a folder, a file
# far over the kind's bound. Each must be refused at once, in one line, exit 2, naming what
# the path is. The options come from ``options.OPTIONS`` (every option whose value is a path),
# the bounds from ``io.FILE_KINDS``: a new path option is covered here without a new test.

#: hostile path -> a word its one-line error must contain.
HOSTILE_PATHS = {
    "dev-zero": "character device",
    "fifo": "FIFO",
    "folder": "directory",
    "oversized": "over the read limit",
}


def path_options() -> list:
    """The options of :data:`kaihara_kf.options.OPTIONS` whose value is a file path."""
    from kaihara_kf.options import OPTIONS

    return [o for o in OPTIONS if o.kind == "path" or "PATH" in (o.metavar or "")]


def file_kind_of(option_name: str) -> str:
    """The :data:`kaihara_kf.io.FILE_KINDS` row an option's file is read as (KeyError if none)."""
    from kaihara_kf.io import FILE_KINDS

    rows = [k for k, spec in FILE_KINDS.items() if spec.option == option_name]
    if not rows:
        raise KeyError(f"option {option_name!r} takes a path but io.FILE_KINDS has no row for it")
    return rows[0]


def hostile_path(how: str, folder: Path, kind: str) -> Path:
    """Make one hostile path of ``how`` (a key of :data:`HOSTILE_PATHS`) in ``folder`` for a file of ``kind``.

    The oversized file is sparse: its size is one byte over the kind's bound
    (1 GiB where the kind has none), costing no disk.
    """
    from kaihara_kf.io import FILE_KINDS

    spec = FILE_KINDS[kind]
    suffix = spec.suffixes[0] if spec.suffixes else ".toml"
    if how == "dev-zero":
        return Path("/dev/zero")
    path = folder / f"{how}{suffix}"
    if how == "fifo":
        os.mkfifo(path)
    elif how == "folder":
        path.mkdir()
    elif how == "oversized":
        with open(path, "wb") as fh:
            fh.truncate((spec.max_bytes or (1 << 30)) + 1)
    else:
        raise ValueError(how)
    return path


def option_argv(option, value: Path, folder: Path) -> list[str]:
    """A CLI call that hands ``value`` to ``option``: ``select`` for reader and selection
    options, ``render`` (which takes every option of the table) otherwise."""
    motion = str(REPO / "assets" / "sample_01.amc")
    if option.group in ("read", "select"):
        return ["select", motion, f"--{option.name}", str(value), "--json"]
    return ["render", motion, f"--{option.name}", str(value), "-o", str(folder / "out.png")]


def path_verdict(code: int, stdout: str, err: list[str], expected: str) -> str | None:
    """``None`` when a hostile path got exit 2 and one error line containing ``expected``."""
    problem = verdict(code, stdout, err)
    if problem is None and code != 2:
        problem = f"exit {code}: the path was accepted"
    if problem is None and expected not in err[0]:
        problem = f"the error does not say {expected!r}: {err[0]}"
    return problem
