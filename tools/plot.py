"""Pictures of an episode like the paper's Figs. 3 and 5: arena, obstacles, target, capture ring and the
agents' trajectories (moving obstacles drawn where they ended, with their tracks)."""

from __future__ import annotations

import numpy as np


def plot_episode(episode, path: str, title: str | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    sc, tr = episode.scenario, episode.trace
    agents = np.array(tr.agents)  # (T, N, 2)
    obstacles = np.array(tr.obstacles) if tr.obstacles and len(tr.obstacles[0]) else np.zeros((len(tr.times), 0, 2))
    target = np.array(tr.target)
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    w, h = sc.arena
    ax.add_patch(Rectangle((0, 0), w, h, fill=False, lw=1.5, color="k"))
    radii = [o.radius for o in sc.obstacles]
    for k, r in enumerate(radii):
        if sc.obstacles[k].velocity != (0.0, 0.0):
            ax.plot(obstacles[:, k, 0], obstacles[:, k, 1], color="0.75", lw=0.8, ls=":")
        ax.add_patch(Circle(obstacles[-1, k], r, color="0.45", alpha=0.8))
    ax.plot(target[:, 0], target[:, 1], color="goldenrod", lw=1, ls="--")
    ax.add_patch(Circle(target[-1], sc.ring.radius, fill=False, color="goldenrod", ls="--", lw=1))
    ax.plot(*target[-1], marker="*", ms=14, color="gold", mec="k")
    colors = plt.cm.tab10(np.arange(agents.shape[1]) % 10)
    for i in range(agents.shape[1]):
        ax.plot(agents[:, i, 0], agents[:, i, 1], color=colors[i], lw=1.4)
        ax.plot(*agents[0, i], marker="o", ms=4, color=colors[i])
        ax.add_patch(Circle(agents[-1, i], sc.agent_radius, color=colors[i], alpha=0.9))
    s = episode.summary
    status = f"captured at {s['capture_time']:.1f} s" if s["captured"] else "not captured"
    ax.set_title(title or f"{s.get('scenario', sc.name)}: {status}, {s['collisions']} collisions")
    ax.set_xlim(-0.3, w + 0.3)
    ax.set_ylim(-0.3, h + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
