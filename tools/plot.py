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
    ring = " (turned ring)" if s.get("capture_criterion") == "turned" else ""
    status = f"captured{ring} at {s['capture_time']:.1f} s" if s["captured"] else f"not captured{ring}"
    ax.set_title(title or f"{s.get('scenario', sc.name)}: {status}, {s['collisions']} collisions")
    ax.set_xlim(-0.3, w + 0.3)
    ax.set_ylim(-0.3, h + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_recording(path: str, out_dir: str) -> list[str]:
    """From a recording: the trajectories in the arena, and each agent's radial error r - r_d and angular
    error phi - phi_d against time (the paper's Figs. 1, 2 and 5). phi_d is what each agent reported in its
    status; without statuses it is recomputed from the world state's assignment basis."""
    import os

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    from agent.encircle import assign_slots, slot_angles
    from tools import recording
    from tools.scene import polar_error

    worlds, phi = [], {}
    for r in recording.read_messages(path):
        if r.schema == recording.WORLD_SCHEMA:
            worlds.append(r.message)
        elif r.schema == recording.STATUS_SCHEMA:
            phi[(int(r.message["tick"]), int(r.message["id"]))] = float(r.message["phi_d"])
    if not worlds:
        raise ValueError(f"{path} has no world states")
    tracks: dict[int, list] = {}
    errors: dict[int, list] = {}
    for w in worlds:
        ids = w["agents"]["id"]
        tx, ty = w["target"]["position"]
        basis = np.asarray(w["basis"]["agent_positions"], dtype=float).reshape(-1, 2)
        fallback = slot_angles(len(ids))[assign_slots(basis, np.asarray(w["basis"]["target_position"]))] if len(ids) else []
        for i, a in enumerate(ids):
            x, y = w["agents"]["state"][i][0:2]
            tracks.setdefault(a, []).append((w["time"], x, y))
            radial, angular = polar_error(x, y, (tx, ty), w["ring"]["radius"], phi.get((w["tick"], a), fallback[i]))
            errors.setdefault(a, []).append((w["time"], radial, angular))
    os.makedirs(out_dir, exist_ok=True)
    last = worlds[-1]
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    wd, ht = last["arena"]
    ax.add_patch(Rectangle((0, 0), wd, ht, fill=False, lw=1.5, color="k"))
    for (x, y), rad in zip(last["obstacles"]["position"], last["obstacles"]["radius"]):
        ax.add_patch(Circle((x, y), rad, color="0.45", alpha=0.8))
    target = np.array([w["target"]["position"] for w in worlds])
    ax.plot(target[:, 0], target[:, 1], color="goldenrod", lw=1, ls="--")
    ax.add_patch(Circle(target[-1], last["ring"]["radius"], fill=False, color="goldenrod", ls="--"))
    colors = plt.cm.tab10(np.arange(len(tracks)) % 10)
    for c, (a, tr) in zip(colors, sorted(tracks.items())):
        tr = np.array(tr)
        ax.plot(tr[:, 1], tr[:, 2], color=c, lw=1.4, label=f"agent {a}")
        ax.plot(*tr[0, 1:], marker="o", ms=4, color=c)
    ax.set_aspect("equal")
    ax.set_xlim(-0.3, wd + 0.3)
    ax.set_ylim(-0.3, ht + 0.3)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"{os.path.basename(path)}: {len(worlds)} world states, {last['time']:.1f} s")
    fig.tight_layout()
    out = [os.path.join(out_dir, "trajectories.png"), os.path.join(out_dir, "errors.png")]
    fig.savefig(out[0], dpi=110)
    plt.close(fig)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for c, (a, e) in zip(colors, sorted(errors.items())):
        e = np.array(e)
        a1.plot(e[:, 0], e[:, 1], color=c, lw=1.2, label=f"agent {a}")
        a2.plot(e[:, 0], np.degrees(e[:, 2]), color=c, lw=1.2)
    a1.set_ylabel("radial error r - r_d (m)")
    a2.set_ylabel("angular error (deg)")
    a2.set_xlabel("time (s)")
    a1.legend(fontsize=7)
    a1.grid(alpha=0.3)
    a2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out[1], dpi=110)
    plt.close(fig)
    return out
