"""Draw a recording's Foxglove channels (/scene, /belief, /tf, /face) at one moment with matplotlib,
decoded with the schemas' own decoder, as docs/foxglove.md shows them:

    placemate record run.mcap        # while a trial runs (placemate demo --keep, placemate trial)
    .venv/bin/python scripts/foxglove_figure.py run.mcap docs/foxglove-scene.png

The moment is two thirds through the recording's pointing rays.
"""

from __future__ import annotations

import io
import sys
from typing import Any

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_protobuf.decoder import DecoderFactory  # noqa: E402

LINE_LIST = 2  # foxglove.LinePrimitive.Type: pairs of points


def decoded(path: str) -> list[tuple[int, str, Any]]:
    factory = DecoderFactory()
    out = []
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if channel.message_encoding == "protobuf":
                decode = factory.decoder_for("protobuf", schema)
                out.append((message.log_time, channel.topic, decode(message.data)))
    return out


def rotation(q: Any) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def main(path: str, out: str) -> None:
    messages = decoded(path)
    rays = [t for t, topic, m in messages if topic == "/scene" and any(e.id == "pointing" for e in m.entities)]
    if not rays:
        sys.exit(f"{path}: no pointing ray on /scene; record while a trial runs")
    moment = rays[len(rays) * 2 // 3]
    entities: dict[str, Any] = {}
    grid = face = None
    frames: dict[str, Any] = {}
    for t, topic, m in messages:
        if t > moment:
            break
        if topic == "/scene":
            entities.update({e.id: e for e in m.entities})
        elif topic == "/belief":
            grid = m
        elif topic == "/face":
            face = m
        elif topic == "/tf":
            frames[m.child_frame_id] = m

    def in_table(frame: str, p: Any) -> np.ndarray:
        if frame == "table":
            return np.asarray(p)
        tf = frames[frame]
        offset = np.array([tf.translation.x, tf.translation.y, tf.translation.z])
        return rotation(tf.rotation) @ np.asarray(p) + offset

    fig = plt.figure(figsize=(12, 6.2))
    ax = fig.add_axes((0.0, 0.0, 0.66, 1.0), projection="3d")
    ax.computed_zorder = False
    table = entities["table"].cubes[0]
    if grid is not None:
        rows = len(grid.data) // grid.row_stride
        cells = np.frombuffer(grid.data, dtype="<f4").reshape(rows, grid.column_count)  # [iy][ix]
        x, y = np.meshgrid(np.linspace(0, table.size.x, grid.column_count + 1), np.linspace(0, table.size.y, rows + 1))
        colours = plt.cm.inferno(0.15 + 0.85 * cells / cells.max())
        ax.plot_surface(x, y, np.zeros_like(x), facecolors=colours, shade=False, rstride=1, cstride=1, alpha=0.9)
    for e in entities.values():
        for c in e.cylinders:
            p = c.pose.position
            ax.bar3d(p.x - 0.035, p.y - 0.035, 0, 0.07, 0.07, c.size.z, color=(c.color.r, c.color.g, c.color.b))
        for c in e.cubes if e.id in ("held", "cell") else []:
            p, s = c.pose.position, c.size
            ax.bar3d(p.x - s.x / 2, p.y - s.y / 2, p.z - s.z / 2, s.x, s.y, s.z,
                     color=(c.color.r, c.color.g, c.color.b), alpha=0.8 if e.id == "held" else 0.5)
        for text in e.texts:
            p = text.pose.position
            ax.text(p.x, p.y, p.z + 0.05, text.text, color="black", fontsize=10, ha="center", fontweight="bold")
        for line in e.lines:
            pts = np.array([in_table(e.frame_id, (q.x, q.y, q.z)) for q in line.points])
            colour = (line.color.r, line.color.g, line.color.b)
            starts, ends = (pts[0::2], pts[1::2]) if line.type == LINE_LIST else (pts[:-1], pts[1:])
            pairs = zip(starts, ends, strict=False)
            for a, b in pairs:
                ax.plot(*zip(a, b, strict=True), color=colour, lw=2.5)
        if e.id == "skeleton":
            joints = np.array([in_table(e.frame_id, (s.pose.position.x, s.pose.position.y, s.pose.position.z))
                               for s in e.spheres])
            ax.scatter(*joints.T, color="goldenrod", s=25, depthshade=False)
        if e.id == "pointing":
            hit = e.spheres[0].pose.position
            ax.scatter([hit.x], [hit.y], [0.0], color="red", s=60, marker="X", depthshade=False)
    for name, tf in frames.items():
        origin = np.array([tf.translation.x, tf.translation.y, tf.translation.z])
        axes = rotation(tf.rotation)
        for k, colour in enumerate("rgb"):
            ax.plot(*zip(origin, origin + 0.15 * axes[:, k], strict=True), color=colour, lw=1.5)
        ax.text(*(origin + 0.05), name, fontsize=8, color="dimgray")
    ax.set_xlim(-0.3, 2.0)
    ax.set_ylim(-0.2, 2.1)
    ax.set_zlim(-0.6, 1.6)
    ax.set_box_aspect((1, 1, 0.88))
    ax.view_init(elev=38, azim=-135)
    ax.set_xlabel("x (m, away from the robot)")
    ax.set_ylabel("y (m, robot's left)")
    ax.set_zlabel("z (m)")
    ax.set_title("/scene, /belief and /tf in the table frame")
    if face is not None:
        axf = fig.add_axes((0.68, 0.25, 0.3, 0.55))
        axf.imshow(plt.imread(io.BytesIO(face.data), format="jpeg"))
        axf.set_axis_off()
        axf.set_title("/face")
    fig.savefig(out, dpi=90)
    print(f"{out}: the moment {moment / 1e9:.2f} s; entities {', '.join(sorted(entities))}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: foxglove_figure.py RECORDING.mcap OUT.png")
    main(sys.argv[1], sys.argv[2])
