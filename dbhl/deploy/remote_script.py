"""A scripted wireless remote for the simulated robot: button presses and stick positions at given
times, and when the gantry lets the robot go.

Script syntax (items separated by spaces or commas, times in seconds since the first valid LowCmd
the robot received):

    1:start        press `start` at 1 s (held for PRESS_S)
    4:ly=1.0       left stick forward from 4 s on (lx, ly, rx, ry in [-1, 1])
    4:release      the gantry lets go of the pelvis at 4 s

The default walks Unitree's safety sequence: start, 2 s move, A, release, stick forward.
"""

from __future__ import annotations

from dataclasses import dataclass

from dbhl.deploy.messages import BUTTONS, make_remote
from dbhl.errors import DbhlError

PRESS_S = 0.2
STICKS = ("lx", "ly", "rx", "ry")
DEFAULT_SCRIPT = "1:start 4:A 4:release 4.5:ly=1.0"


@dataclass(frozen=True)
class RemoteEvent:
    time: float
    kind: str  # "button", "stick" or "release"
    name: str = ""
    value: float = 0.0


def parse_script(text: str) -> tuple[RemoteEvent, ...]:
    events = []
    for item in text.replace(",", " ").split():
        when, sep, what = item.partition(":")
        try:
            t = float(when)
        except ValueError:
            t = -1.0
        if not sep or t < 0:
            raise DbhlError(f"remote script item {item!r}: expected TIME:EVENT with TIME >= 0 "
                            f"(e.g. 1:start, 4:ly=1.0, 4:release)")
        if what == "release":
            events.append(RemoteEvent(t, "release"))
        elif "=" in what:
            stick, _, value = what.partition("=")
            try:
                v = float(value)
            except ValueError:
                v = float("nan")
            if stick not in STICKS or not -1.0 <= v <= 1.0:
                raise DbhlError(f"remote script item {item!r}: sticks are {', '.join(STICKS)} "
                                f"with a value in [-1, 1]")
            events.append(RemoteEvent(t, "stick", stick, v))
        elif what in BUTTONS:
            events.append(RemoteEvent(t, "button", what))
        else:
            raise DbhlError(f"remote script item {item!r}: unknown event {what!r}; allowed: "
                            f"release, a stick ({', '.join(STICKS)})=V or a button "
                            f"({', '.join(BUTTONS)})")
    return tuple(sorted(events, key=lambda e: e.time))


class RemoteScript:
    """The remote's 40 bytes and the gantry at time t (seconds since the script started)."""

    def __init__(self, events: tuple[RemoteEvent, ...]) -> None:
        self.events = events
        self.release_time = min((e.time for e in events if e.kind == "release"),
                                default=float("inf"))

    def remote(self, t: float) -> bytes:
        pressed = tuple(e.name for e in self.events
                        if e.kind == "button" and e.time <= t < e.time + PRESS_S)
        sticks = dict.fromkeys(STICKS, 0.0)
        for e in self.events:
            if e.kind == "stick" and e.time <= t:
                sticks[e.name] = e.value
        return make_remote(pressed, **sticks)

    def released(self, t: float) -> bool:
        return t >= self.release_time
