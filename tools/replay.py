"""`hunt replay FILE.mcap`: republish the recorded Zenoh messages with their original spacing (log times),
`--speed` times faster, only those whose key matches `--key`; each payload is the msgpack of the recorded
JSON, which decodes equal to the original message. Garbled originals (`_raw/...`) are replayed byte for byte.
While it replays the world states of an episode it holds that world's token (`<p>/alive/world/<episode>`), so
agents on the bench follow the replayed episode as they would the live one."""

from __future__ import annotations

import base64
import fnmatch
import sys
import time

import msgpack

from tools import recording
from tools.net import Keys, Stopper, open_session


def key_matches(key: str, pattern: str) -> bool:
    """Zenoh-style: `*` is one chunk, `**` any number of chunks."""
    import zenoh

    try:
        return zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(key))
    except Exception:
        return fnmatch.fnmatch(key, pattern)


def messages_to_replay(path: str, pattern: str | None):
    for r in recording.read_messages(path):
        if r.schema == recording.RAW_SCHEMA:
            key, payload = r.message["key"], base64.b64decode(r.message["base64"])
        elif r.topic.startswith("/") or r.schema in (recording.ALIVE_SCHEMA,):
            continue  # scenes and liveliness are ours, not Zenoh messages
        else:
            key, payload = r.topic, msgpack.packb(r.message, use_bin_type=True)
        if pattern is None or key_matches(key, pattern):
            yield r.log_time, key, payload


def hold_world_token(session, tokens: dict, key: str, payload: bytes) -> None:
    """Hold the token of the episode this world state belongs to (and no longer the last one's)."""
    prefix = key[: -len("/world/state")]
    try:
        episode = int(msgpack.unpackb(payload, raw=False)["episode"])
    except Exception:
        return
    held = tokens.get(prefix)
    if held is None or held[0] != episode:
        if held is not None:
            held[1].undeclare()
        tokens[prefix] = (episode, session.liveliness().declare_token(Keys(prefix).alive_world(episode)))
        time.sleep(0.05)  # the token before the states it vouches for


def run(args) -> int:
    import os

    if not os.path.isfile(args.file):
        print(f"hunt replay: error: no such recording {args.file}", file=sys.stderr)
        return 2
    if args.speed <= 0:
        print("hunt replay: error: --speed must be > 0", file=sys.stderr)
        return 2
    items = list(messages_to_replay(args.file, args.key))
    if not items:
        print(f"hunt replay: nothing to replay in {args.file}" + (f" for {args.key}" if args.key else ""), file=sys.stderr)
        return 1
    stopper = Stopper()
    sent = 0
    with open_session(args) as session:
        time.sleep(args.wait)  # let subscribers find this session
        start_wall, start_log = time.monotonic(), items[0][0]
        tokens: dict[str, tuple] = {}  # prefix -> (episode, token)
        for log_time, key, payload in items:
            due = start_wall + (log_time - start_log) / 1e9 / args.speed
            if stopper.wait(max(0.0, due - time.monotonic())):
                break
            if key.endswith("/world/state"):
                hold_world_token(session, tokens, key, payload)
            session.put(key, payload)
            sent += 1
        time.sleep(0.2)
        for _, token in tokens.values():
            token.undeclare()
    print(f"replayed {sent} of {len(items)} messages from {args.file}")
    return 130 if stopper.stopped else 0
