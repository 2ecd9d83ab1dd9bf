"""The fault schedule of `hunt sim --inject`: ACTION:ROLE[:ID]@TIME[+DURATION].

    kill:agent:2@5s          SIGKILL agent 2 at episode time 5 s
    term:agent:2@5s          SIGTERM (a clean exit)
    stop:agent:1@4s+2s       SIGSTOP agent 1 at 4 s, SIGCONT 2 s (wall clock) later
    kill:coordinator@6s      also: stop:coordinator, kill:world, stop:world@3s+1s
    start:coordinator@9s     start a (new) coordinator
    start:agent:5@6s         a new agent joins the hunt
    kill:radio@8s            the rehearsal's radio bridge (also term, stop)         --rehearsal only
    occlude:cf1@5s+1s        the motion capture loses rigid body cf1 for 1 s          --rehearsal only
    bad:agent:2@5s[+2s]      hostile setpoints on agent 2's key for 2 s (NaN, 1e39, 90 deg, 5000 deg/s)  --rehearsal only

TIME is episode (simulated) time, so a schedule means the same in lockstep and realtime; DURATION is wall time.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ACTIONS = ("kill", "term", "stop", "start", "occlude", "bad")
ROLES = ("agent", "coordinator", "world", "radio")
REHEARSAL_ONLY = ("occlude", "bad")  # and every fault of the radio
BAD_FOR = 2.0  # s of hostile setpoints when `bad` names no duration
_PATTERN = re.compile(r"^(?P<action>[a-z]+):(?P<role>[A-Za-z0-9_.-]+?)(?::(?P<id>\d+))?@(?P<at>\d+(?:\.\d*)?)s?(?:\+(?P<dur>\d+(?:\.\d*)?)s?)?$")


class FaultError(ValueError):
    pass


@dataclass(frozen=True)
class Fault:
    action: str
    role: str
    agent_id: int | None
    at: float  # s of episode time
    duration: float | None = None  # s of wall time (stop only)

    @property
    def rehearsal_only(self) -> bool:
        return self.action in REHEARSAL_ONLY or self.role == "radio"

    @property
    def text(self) -> str:
        who = self.role if self.agent_id is None else f"{self.role}:{self.agent_id}"
        return f"{self.action}:{who}@{self.at:g}s" + (f"+{self.duration:g}s" if self.duration is not None else "")


def parse(text: str) -> Fault:
    m = _PATTERN.match(text.strip())
    if not m:
        raise FaultError(f"--inject {text!r}: expected ACTION:ROLE[:ID]@SECONDS[+SECONDS], e.g. kill:agent:2@5s")
    action, role, ident, dur = m["action"], m["role"], m["id"], m["dur"]
    if action not in ACTIONS:
        raise FaultError(f"--inject {text!r}: action must be one of {', '.join(ACTIONS)}")
    if action == "occlude":  # the role is a rigid body's name
        if dur is None or ident is not None:
            raise FaultError(f"--inject {text!r}: occlude names a body and a duration (occlude:cf1@5s+1s)")
        return Fault(action, role, None, float(m["at"]), float(dur))
    if role not in ROLES:
        raise FaultError(f"--inject {text!r}: role must be one of {', '.join(ROLES)}")
    if (role == "agent") != (ident is not None):
        raise FaultError(f"--inject {text!r}: an agent needs an id (agent:2), the coordinator, the world and the radio none")
    if action == "bad":
        if role != "agent":
            raise FaultError(f"--inject {text!r}: bad setpoints go on an agent's key (bad:agent:2@5s)")
        return Fault(action, role, int(ident), float(m["at"]), BAD_FOR if dur is None else float(dur))
    if (action == "stop") != (dur is not None):
        raise FaultError(f"--inject {text!r}: stop needs a duration (stop:agent:1@4s+2s), other actions none")
    if action == "start" and role in ("world", "radio"):
        raise FaultError(f"--inject {text!r}: the {role} cannot be started mid-episode")
    return Fault(action, role, None if ident is None else int(ident), float(m["at"]), None if dur is None else float(dur))
