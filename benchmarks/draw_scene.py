"""A picture of the live 3D scene for the README, drawn with matplotlib (not a Foxglove screenshot): the
`foxglove.SceneUpdate` messages of a recording are the bytes `hunt view` serves (one scene builder,
tools/scene.py), decoded here with the schema stored beside them and drawn primitive by primitive: cylinders,
spheres, cubes, lines and text, in the colours and sizes the message gives.

    pip install protobuf   # only for this script
    hunt sim --scenario moving --obstacles 20 --seed 4 --record /tmp/live.mcap
    python benchmarks/draw_scene.py /tmp/live.mcap --at 0.5 --out docs/img/live_scene.png

`--at F`: the scene at that fraction of the recording.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def scene_class(schema_data: bytes):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.SceneUpdate"))


def rgba(c):
    return (c.r, c.g, c.b, c.a)


def draw(update, out: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(9, 7.5), facecolor="#15181d")
    ax = fig.add_subplot(projection="3d", computed_zorder=False)
    ax.set_facecolor("#15181d")
    theta = np.linspace(0, 2 * np.pi, 40)
    for e in update.entities:
        for c in e.cylinders:
            p, s = c.pose.position, c.size
            x, y = p.x + s.x / 2 * np.cos(theta), p.y + s.y / 2 * np.sin(theta)
            z0, z1 = p.z - s.z / 2, p.z + s.z / 2
            ax.plot_surface(np.vstack([x, x]), np.vstack([y, y]), np.vstack([np.full_like(x, z0), np.full_like(x, z1)]),
                            color=rgba(c.color), linewidth=0, shade=True)
            from mpl_toolkits.mplot3d.art3d import Poly3DCollection

            ax.add_collection3d(Poly3DCollection([list(zip(x, y, np.full_like(x, z1)))], color=rgba(c.color)))
        for line in e.lines:
            pts = np.array([[q.x, q.y, q.z] for q in line.points])
            if len(pts) == 0:
                continue
            if line.type == 1:  # LINE_LOOP
                pts = np.vstack([pts, pts[:1]])
            ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=rgba(line.color), lw=max(0.6, line.thickness * 40))
        for cube in e.cubes:
            p, s = cube.pose.position, cube.size
            xs = [p.x - s.x / 2, p.x + s.x / 2, p.x + s.x / 2, p.x - s.x / 2]
            ys = [p.y - s.y / 2, p.y - s.y / 2, p.y + s.y / 2, p.y + s.y / 2]
            from mpl_toolkits.mplot3d.art3d import Poly3DCollection

            ax.add_collection3d(Poly3DCollection([list(zip(xs, ys, [p.z] * 4))], color=rgba(cube.color)))
        for sp in e.spheres:
            p = sp.pose.position
            ax.scatter([p.x], [p.y], [p.z], s=(sp.size.x * 28) ** 2, color=rgba(sp.color), depthshade=False, edgecolors="white", linewidths=0.4)
        for t in e.texts:
            p = t.pose.position
            ax.text(p.x, p.y, p.z, t.text, color="white", fontsize=7)
    arena = next(e for e in update.entities if e.id == "arena").lines[0].points
    w, h = max(q.x for q in arena), max(q.y for q in arena)
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    ax.set_zlim(0, 2.5)
    ax.set_box_aspect((w, h, 2.5 * 1.6))
    ax.view_init(elev=48, azim=-70)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_pane_color((0.09, 0.1, 0.12, 1))
        axis.label.set_color("0.7")
        axis.set_tick_params(colors="0.6", labelsize=7)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zticks([0, 1, 2])
    ax.set_title(title, color="0.85", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=110, facecolor=fig.get_facecolor())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--at", type=float, default=0.5)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    from tools import recording

    scenes = [(s, m) for s, ch, m in recording.read_records(a.file) if ch.topic == recording.SCENE_TOPIC]
    schema, message = scenes[min(len(scenes) - 1, int(a.at * len(scenes)))]
    update = scene_class(bytes(schema.data)).FromString(message.data)
    agents = [e for e in update.entities if e.id.startswith("agent/")]
    modes = sorted({t.text.split()[1] for e in agents for t in e.texts})
    draw(update, a.out, f"/scene (foxglove.SceneUpdate) of {os.path.basename(a.file)}, {len(agents)} agents ({', '.join(modes)}), "
                        "drawn with matplotlib")
    print(f"wrote {a.out} from scene {scenes.index((schema, message)) + 1} of {len(scenes)}")


if __name__ == "__main__":
    main()
