"""Test helpers: edited copies of real motion files (AMC/ASF/BVH text), written into a test's tmp_path.

Every edit works on the file's own text, so what is compared is exactly the original
except for the change a test makes.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path
from typing import Callable

import numpy as np

from kaihara_kf.rotations import axis_matrix, euler_to_matrix, matrix_to_euler

Edit = Callable[[int, str, list], list]


def edit_amc(text: str, edit: Edit) -> str:
    """Apply ``edit(frame_index, bone, values) -> values`` to every bone line of an AMC."""
    out, frame = [], -1
    for line in text.splitlines():
        tokens = line.split()
        if len(tokens) == 1 and tokens[0].isdigit():
            frame += 1
        elif frame >= 0 and tokens and not tokens[0][0].isdigit() and not line.startswith((":", "#")):
            values = [float(v) for v in tokens[1:]]
            new = edit(frame, tokens[0], values)
            if new is not values:
                line = tokens[0] + " " + " ".join(f"{v:.9g}" for v in new)
        out.append(line)
    return "\n".join(out) + "\n"


def copy_clip(src_amc: Path, dst_dir: Path, name: str | None = None, amc_text: str | None = None,
              asf_text: str | None = None) -> Path:
    """Copy an AMC (optionally replaced by ``amc_text``) and its ASF into ``dst_dir``; return the AMC."""
    dst_dir.mkdir(parents=True, exist_ok=True)
    asf = src_amc.with_name(src_amc.name.split("_")[0] + ".asf")
    name = name or src_amc.stem
    subject = name.split("_")[0]
    out = dst_dir / f"{name}.amc"
    out.write_text(amc_text if amc_text is not None else src_amc.read_text())
    if asf_text is not None:
        (dst_dir / f"{subject}.asf").write_text(asf_text)
    else:
        shutil.copyfile(asf, dst_dir / f"{subject}.asf")
    return out


def turn_and_move_root(skeleton, yaw_deg: float, shift_m) -> Edit:
    """An edit that turns the whole capture about +y by ``yaw_deg`` and moves it by ``shift_m``
    (metres): only the root's channels change."""
    chans = list(skeleton.channels[0])
    rot = [c for c in chans if c[0] == "r"]
    order = "".join(c[1] for c in rot)
    Y = axis_matrix("y", np.radians(yaw_deg))
    C = skeleton.axes[0]
    to_file = 1.0 / skeleton.length_to_metres
    offset = np.asarray(skeleton.root_offset, dtype=float)
    shift = np.asarray(shift_m, dtype=float) * to_file

    def edit(frame, bone, values):
        if bone != "root":
            return values
        v = dict(zip(chans, values))
        t = np.array([v.get("tx", 0.0), v.get("ty", 0.0), v.get("tz", 0.0)])
        M = euler_to_matrix(np.radians([v[c] for c in rot]), order)
        R = C @ M @ C.T  # the root's rotation in the world
        t_new = Y @ (offset + t) - offset + shift
        M_new = C.T @ (Y @ R) @ C
        angles = np.degrees(matrix_to_euler(M_new, order))
        v.update(tx=t_new[0], ty=t_new[1], tz=t_new[2])
        v.update({c: a for c, a in zip(rot, angles)})
        return [v[c] for c in chans]
    return edit


def add_to_channel(bone: str, index: int, amount, frames: range) -> Edit:
    """An edit adding ``amount`` (a number, or a function of the frame) to one channel over ``frames``."""
    def edit(frame, name, values):
        if name != bone or frame not in frames:
            return values
        out = list(values)
        out[index] += amount(frame) if callable(amount) else amount
        return out
    return edit


def rename_acclaim(asf_text: str, amc_text: str, names: dict) -> tuple[str, str]:
    """Rename bones in an ASF (``name`` lines and the hierarchy) and its AMC (bone lines)."""
    def asf_line(line):
        m = re.match(r"(\s*name\s+)(\S+)(\s*)$", line)
        if m and m.group(2) in names:
            return m.group(1) + names[m.group(2)] + m.group(3)
        return line
    lines = [asf_line(line) for line in asf_text.splitlines()]
    start = next(i for i, line in enumerate(lines) if line.strip().startswith(":hierarchy"))
    for i in range(start + 1, len(lines)):
        tokens = lines[i].split()
        if tokens and tokens[0] not in ("begin", "end"):
            lines[i] = "  " + " ".join(names.get(t, t) for t in tokens)
    amc = []
    for line in amc_text.splitlines():
        tokens = line.split(maxsplit=1)
        if tokens and tokens[0] in names:
            line = names[tokens[0]] + (" " + tokens[1] if len(tokens) > 1 else "")
        amc.append(line)
    return "\n".join(lines) + "\n", "\n".join(amc) + "\n"


def scale_asf_length(asf_text: str, bone: str, add_units: float) -> str:
    """Add ``add_units`` (file length units) to one bone's ``length``."""
    out, current = [], None
    for line in asf_text.splitlines():
        m = re.match(r"\s*name\s+(\S+)", line)
        if m:
            current = m.group(1)
        m = re.match(r"(\s*length\s+)(\S+)(.*)$", line)
        if m and current == bone:
            line = f"{m.group(1)}{float(m.group(2)) + add_units:.9g}{m.group(3)}"
        out.append(line)
    return "\n".join(out) + "\n"


def bvh_every_other_frame(text: str) -> str:
    """A BVH at half the rate: every other frame kept, the frame time doubled."""
    head, motion = text.split("MOTION", 1)
    lines = motion.strip("\r\n").splitlines()
    time_line = next(i for i, line in enumerate(lines) if line.strip().lower().startswith("frame time:"))
    rows = [row for row in lines[time_line + 1:] if row.strip()]
    kept = rows[::2]
    fps = round(1.0 / float(lines[time_line].split(":", 1)[1]))
    out = [f"Frames: {len(kept)}", f"Frame Time: {2.0 / fps:.10f}", *kept]
    return head + "MOTION\n" + "\n".join(out) + "\n"
