"""Test helpers: write a Skeleton/values back out as ASF/AMC text with chosen orders."""

from __future__ import annotations

import numpy as np

from kaihara_kf.rotations import euler_to_matrix, matrix_to_euler


def write_asf(sk, *, axis_orders=None, dof_orders=None, root_order=None, eol="\n", length_unit=None) -> str:
    """ASF text for ``sk``; ``axis_orders``/``dof_orders`` map bone name -> new order."""
    axis_orders = axis_orders or {}
    dof_orders = dof_orders or {}
    unit = 0.0254 / sk.length_to_metres if length_unit is None else length_unit
    scale = unit / (0.0254 / sk.length_to_metres)
    deg = "deg" if sk.angle_to_radians != 1.0 else "rad"
    to_file = 1.0 / sk.angle_to_radians
    lines = [
        "# written by tests/_acclaim.py",
        ":version 1.10",
        ":name test",
        ":units",
        "  mass 1.0",
        f"  length {float(unit):.17g}",
        f"  angle {deg}",
        ":documentation",
        "  generated",
        ":root",
        f"   order {' '.join(c.upper() for c in (root_order or sk.channels[0]))}",
        "   axis XYZ",
        "   position {:.17g} {:.17g} {:.17g}".format(*(sk.root_offset * scale)),
        "   orientation 0 0 0",
        ":bonedata",
    ]
    for i, name in enumerate(sk.names[1:], start=1):
        vec = sk.offsets[i] * scale
        length = float(np.linalg.norm(vec))
        direction = vec / length if length > 0 else np.array([0.0, 1.0, 0.0])
        order = axis_orders.get(name, "XYZ")
        axis = np.degrees(matrix_to_euler(sk.axes[i], order)) if deg == "deg" else matrix_to_euler(sk.axes[i], order)
        lines += [
            "  begin",
            f"     id {i}",
            f"     name {name}",
            "     direction {:.17g} {:.17g} {:.17g}".format(*direction),
            f"     length {length:.17g}",
            "     axis {:.17g} {:.17g} {:.17g} {}".format(*axis, order),
        ]
        dof = dof_orders.get(name, sk.channels[i])
        if dof:
            lines.append("    dof " + " ".join(dof))
            lines.append("    limits " + " ".join("(-inf inf)" for _ in dof))
        lines.append("  end")
    lines += [":hierarchy", "  begin"]
    kids: dict[int, list[str]] = {}
    for i in range(1, len(sk.names)):
        kids.setdefault(int(sk.parents[i]), []).append(sk.names[i])
    for parent, children in kids.items():
        lines.append(f"    {sk.names[parent]} {' '.join(children)}")
    lines.append("  end")
    return eol.join(lines) + eol


def rewrite_values(sk, values, dof_orders, root_order=None):
    """Per-bone value blocks for new dof orders, with Euler angles recomputed."""
    blocks = {}
    for i, (name, sl) in enumerate(zip(sk.names, sk.channel_slices())):
        old = list(sk.channels[i])
        if not old:
            continue
        block = values[:, sl]
        new = list((root_order if i == 0 and root_order else dof_orders.get(name, old)))
        out = np.zeros((values.shape[0], len(new)))
        rot_old = [c for c in old if c[0] == "r"]
        rot_new = [c for c in new if c[0] == "r"]
        if rot_old and "".join(rot_old) != "".join(rot_new):
            angles = block[:, [old.index(c) for c in rot_old]] * sk.angle_to_radians
            R = euler_to_matrix(angles, "".join(c[1] for c in rot_old))
            new_angles = matrix_to_euler(R, "".join(c[1] for c in rot_new)) / sk.angle_to_radians
            for k, c in enumerate(rot_new):
                out[:, new.index(c)] = new_angles[:, k]
        for c in new:
            if c in old and not (c[0] == "r" and "".join(rot_old) != "".join(rot_new)):
                out[:, new.index(c)] = block[:, old.index(c)]
        blocks[name] = (new, out)
    return blocks


def write_amc(blocks, n_frames, *, bone_order=None, eol="\n", fmt="{:.12g}") -> str:
    names = bone_order or list(blocks)
    lines = ["#!OML:ASF test.asf", ":FULLY-SPECIFIED", ":DEGREES"]
    for f in range(n_frames):
        lines.append(str(f + 1))
        for name in names:
            _, vals = blocks[name]
            lines.append(name + " " + " ".join(fmt.format(v) for v in vals[f]))
    return eol.join(lines) + eol
