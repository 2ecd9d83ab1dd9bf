"""`hunt acl --agents N --out DIR [--tls --host H]`: Zenoh configurations that decide who may command a drone.

Writes a router configuration with user/password authentication and access control (deny by default), one
client configuration per role (world, coordinator, agent-<i>, recorder, viewer, radio, pilot) with its own
credentials, the password dictionary, and with `--tls` a CA, the router's certificate and TLS endpoints
(openssl). The rules: agent i speaks only as agent i, on every key: it puts only on `<p>/agent/i/**`
(setpoints, claims, status, hello), asks only `<p>/coordinator/turn/i` and `<p>/coordinator/claim/i`, and holds
only `<p>/alive/agent/i/**`; only the world puts on `<p>/world/**` and holds `<p>/alive/world/*`; only the
coordinator answers `<p>/coordinator/*/*`, puts `<p>/coordinator/round` and holds `<p>/alive/coordinator/*`;
only the radio puts its drones' state on `<p>/radio/status` and answers `<p>/radio/stop`; only the pilot
(`hunt stop --config pilot.json5`) asks it; the
recorder and the viewer only listen.
Run the router with `hunt router --config DIR/router.json5` and each program with `--config DIR/<role>.json5`.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import subprocess
import sys

ALL_IN = ["put", "delete", "query", "reply", "declare_subscriber", "declare_queryable", "liveliness_token",
          "declare_liveliness_subscriber", "liveliness_query"]


def roles(n_agents: int, p: str) -> dict[str, dict]:
    """Per role: what it may send (ingress at the router) and receive (egress), as {message: [key exprs]}."""
    listen_alive = {"declare_liveliness_subscriber": [f"{p}/alive/**"], "liveliness_query": [f"{p}/alive/**"]}
    # Everyone may learn of others' declarations (a client only sends data it knows a subscriber for): the
    # rules on data (put, query, reply) are what protect the drones.
    hear_alive = {"liveliness_token": [f"{p}/alive/**"], "declare_subscriber": [f"{p}/**"], "declare_queryable": [f"{p}/**"],
                  "declare_liveliness_subscriber": [f"{p}/alive/**"]}
    queries = [f"{p}/coordinator/turn/*", f"{p}/coordinator/claim/*"]
    to_world = [f"{p}/agent/*/setpoint", f"{p}/agent/*/status", f"{p}/agent/*/hello", f"{p}/coordinator/round", f"{p}/radio/status"]
    to_coordinator = [f"{p}/agent/*/claim", f"{p}/agent/*/hello", f"{p}/world/state"]
    out = {
        "world": (
            {"put": [f"{p}/world/**"], "declare_subscriber": to_world, "liveliness_token": [f"{p}/alive/world/*"], **listen_alive},
            {"put": to_world, **hear_alive, "reply": [f"{p}/alive/**"]},
        ),
        "coordinator": (
            {"declare_queryable": queries, "reply": queries, "put": [f"{p}/coordinator/round"], "declare_subscriber": to_coordinator,
             "liveliness_token": [f"{p}/alive/coordinator/*"], **listen_alive},
            {"query": queries, "put": to_coordinator, **hear_alive, "reply": [f"{p}/alive/**"]},
        ),
        "recorder": (
            {"declare_subscriber": [f"{p}/**"], "liveliness_token": [f"{p}/alive/recorder"], **listen_alive},
            {"put": [f"{p}/**"], **hear_alive, "reply": [f"{p}/alive/**"]},
        ),
        "viewer": (  # hunt view: listens like the recorder
            {"declare_subscriber": [f"{p}/**"], "liveliness_token": [f"{p}/alive/viewer"], **listen_alive},
            {"put": [f"{p}/**"], **hear_alive, "reply": [f"{p}/alive/**"]},
        ),
        "radio": (
            {"declare_subscriber": [f"{p}/agent/*/setpoint", f"{p}/world/poses", f"{p}/world/state"],
             "put": [f"{p}/radio/status"], "declare_queryable": [f"{p}/radio/stop"], "reply": [f"{p}/radio/stop"],
             "liveliness_token": [f"{p}/alive/radio/**"], **listen_alive},
            {"put": [f"{p}/agent/*/setpoint", f"{p}/world/poses", f"{p}/world/state"], "query": [f"{p}/radio/stop"], **hear_alive,
             "reply": [f"{p}/alive/**"]},
        ),
        "pilot": (
            {"query": [f"{p}/radio/stop"]},
            {"reply": [f"{p}/radio/stop"], **hear_alive},
        ),
    }
    for i in range(n_agents):
        own = [f"{p}/coordinator/turn/{i}", f"{p}/coordinator/claim/{i}"]  # an agent asks as itself only
        out[f"agent-{i}"] = (
            {"put": [f"{p}/agent/{i}/**"], "query": own, "declare_subscriber": [f"{p}/world/**", f"{p}/agent/*/hello"],
             "liveliness_token": [f"{p}/alive/agent/{i}/**"], **listen_alive},
            {"put": [f"{p}/world/**", f"{p}/agent/*/hello"], "reply": own + [f"{p}/alive/**"], **hear_alive},
        )
    return out


def access_control(n_agents: int, prefix: str) -> dict:
    rules, subjects, policies = [], [], []
    for role, (send, receive) in roles(n_agents, prefix).items():
        subjects.append({"id": role, "usernames": [role]})
        ids = []
        for flow, perms in (("ingress", send), ("egress", receive)):
            for message, keys in perms.items():
                rid = f"{role}-{flow}-{message}"
                rules.append({"id": rid, "messages": [message], "flows": [flow], "permission": "allow", "key_exprs": keys})
                ids.append(rid)
        policies.append({"rules": ids, "subjects": [role]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def make_certs(out: str, host: str) -> dict[str, str]:
    """A CA and a router certificate for `host` (name or IP), with openssl."""
    if shutil.which("openssl") is None:
        raise RuntimeError("--tls needs the openssl command")
    ca_key, ca, key, csr, cert = (os.path.join(out, f) for f in ("ca.key", "ca.pem", "router.key", "router.csr", "router.pem"))
    san = f"IP:{host}" if host.replace(".", "").isdigit() else f"DNS:{host}"
    ext = os.path.join(out, "router.ext")
    with open(ext, "w") as f:
        f.write(f"subjectAltName={san}\nbasicConstraints=CA:FALSE\nkeyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth\n")
    for cmd in (
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", ca_key, "-out", ca, "-days", "825", "-subj", "/CN=hunt swarm CA"],
        ["openssl", "req", "-newkey", "rsa:2048", "-nodes", "-keyout", key, "-out", csr, "-subj", f"/CN={host}"],
        ["openssl", "x509", "-req", "-in", csr, "-CA", ca, "-CAkey", ca_key, "-CAcreateserial", "-out", cert, "-days", "825", "-extfile", ext],
    ):
        subprocess.run(cmd, check=True, capture_output=True)
    for f in (ca_key, key):
        os.chmod(f, 0o600)
    return {"ca": ca, "key": key, "cert": cert}


def generate(out: str, n_agents: int, prefix: str = "hunt", host: str = "127.0.0.1", port: int = 7447, tls: bool = False) -> list[str]:
    os.makedirs(out, exist_ok=True)
    names = list(roles(n_agents, prefix))
    passwords = {r: secrets.token_urlsafe(18) for r in names}
    users = os.path.join(out, "users.txt")
    with open(users, "w") as f:
        f.writelines(f"{r}:{pw}\n" for r, pw in passwords.items())
    os.chmod(users, 0o600)
    scheme = "tls" if tls else "tcp"
    router = {
        "mode": "router",
        "listen": {"endpoints": [f"{scheme}/{'0.0.0.0' if host != '127.0.0.1' else host}:{port}"]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": os.path.abspath(users)}}},
        "access_control": access_control(n_agents, prefix),
    }
    link = {}
    if tls:
        certs = make_certs(out, host)
        router["transport"]["link"] = {"tls": {"listen_private_key": os.path.abspath(certs["key"]),
                                               "listen_certificate": os.path.abspath(certs["cert"])}}
        link = {"link": {"tls": {"root_ca_certificate": os.path.abspath(certs["ca"])}}}
    written = [os.path.join(out, "router.json5")]
    with open(written[0], "w") as f:
        json.dump(router, f, indent=2)
    for role in names:
        client = {"mode": "client", "connect": {"endpoints": [f"{scheme}/{host}:{port}"]}, "scouting": {"multicast": {"enabled": False}},
                  "transport": {"auth": {"usrpwd": {"user": role, "password": passwords[role]}}, **link}}
        path = os.path.join(out, f"{role}.json5")
        with open(path, "w") as f:
            json.dump(client, f, indent=2)
        os.chmod(path, 0o600)
        written.append(path)
    return written


def run(args) -> int:
    try:
        files = generate(args.out, args.agents, args.prefix, args.host, args.port, args.tls)
    except (OSError, RuntimeError, subprocess.CalledProcessError) as exc:
        print(f"hunt acl: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {len(files)} files to {args.out}: hunt router --config {files[0]}; each program --config {args.out}/<role>.json5")
    return 0
