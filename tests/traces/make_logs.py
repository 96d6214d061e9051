#!/usr/bin/env python3
"""Writes the teleop input logs of the recorded scenarios (tests/traces/*.log).

The logs are the inputs of the replay tests and are committed; this script documents how
they were made and rewrites them identically. Each log is what a PC remote would send:
one command line every 50 ms (the remote sends about every 20 ms; anything faster than the
250 ms teleop watchdog keeps the robot going), starting 23 ms after the bus starts (off the 10 ms gait ticks, as a real remote is).
Format: procs/replay/src/log.rs, docs/replay.md.

    python3 tests/traces/make_logs.py        # from the repository root
"""

import math
import os

HERE = os.path.dirname(os.path.abspath(__file__))
PERIOD_US = 50_000
START_US = 23_000


def num(x):
    s = f"{x:.4f}".rstrip("0")
    return s + "0" if s.endswith(".") else s


def line(seq, vx=0.0, vy=0.0, yaw_rate=0.0, height=0.07, yaw=0.0, pitch=0.0, roll=0.0, gait=None):
    fields = [
        ("v", "1"),
        ("seq", str(seq)),
        ("vx", num(vx)),
        ("vy", num(vy)),
        ("yaw_rate", num(yaw_rate)),
        ("height", num(height)),
        ("yaw", num(yaw)),
        ("pitch", num(pitch)),
        ("roll", num(roll)),
    ]
    body = ",".join(f'"{k}":{v}' for k, v in fields)
    if gait is not None:
        body += f',"gait":"{gait}"'
    return "{" + body + "}"


def write(name, about, until_us, end_us, command, directives=()):
    """`command(t_s)` gives the keyword arguments of `line` at t (s); commands are sent from
    START_US up to (excluding) `until_us`; `directives` are (t_us, text) pairs."""
    entries = []
    seq = 1
    t = START_US
    while t < until_us:
        entries.append((t, line(seq, **command(t / 1e6))))
        seq += 1
        t += PERIOD_US
    entries.extend(directives)
    entries.sort(key=lambda e: e[0])
    with open(os.path.join(HERE, name), "w") as f:
        f.write("# hexapod-teleop-log v1\n")
        for a in about:
            f.write(f"# {a}\n")
        f.write("# written by tests/traces/make_logs.py\n")
        for t, text in entries:
            f.write(f"{t} {text}\n")
        f.write(f"{end_us} !end\n")


write(
    "standing.log",
    ["Standing still at the default height: motors off, targets, motors on, then steady."],
    800_000,
    800_000,
    lambda t: {},
)

write(
    "walk-tripod.log",
    [
        "Walking forward in the tripod gait at 0.06 m/s; the commands stop at 1.4 s (a lost link)",
        "and the teleop watchdog (250 ms) ramps the robot to a stop.",
    ],
    1_400_000,
    2_000_000,
    lambda t: {"vx": 0.06, "gait": "tripod"},
)

write(
    "turn.log",
    ["Walking a curve: 0.03 m/s forward while turning left at 0.25 rad/s."],
    1_500_000,
    1_500_000,
    lambda t: {"vx": 0.03, "yaw_rate": 0.25},
)

write(
    "gait-switch.log",
    [
        "Tripod at 0.04 m/s, then ripple asked for at 0.523 s: the planner stops, settles the",
        "feet, switches at the standstill and walks on in ripple.",
    ],
    2_000_000,
    2_000_000,
    lambda t: {"vx": 0.04, "gait": "tripod" if t < 0.5 else "ripple"},
)

# The robot lies on its belly at power-up and stands up when the motors come on (the body of
# `[sim] physics`), which takes about half a second: the sweep starts at 0.8 s, standing.
SWEEP_FROM_S = 0.8


def body_pose(t):
    if t < SWEEP_FROM_S:
        return {}
    t -= SWEEP_FROM_S
    return {
        "height": 0.07 + 0.01 * math.sin(2 * math.pi * t / 1.5),
        "roll": 0.15 * math.sin(2 * math.pi * t / 1.0),
        "pitch": 0.15 * math.sin(2 * math.pi * t / 1.0 + math.pi / 2),
        "yaw": 0.2 * math.sin(2 * math.pi * t / 1.5),
    }


write(
    "body-pose.log",
    [
        "Standing up (power-up lying on the belly), then from 0.8 s sweeping the body pose:",
        "height, roll, pitch and yaw within their limits.",
    ],
    2_300_000,
    2_300_000,
    body_pose,
)

write(
    "servo-silent.log",
    [
        "Walking at 0.04 m/s; the data line of servo 7 (leg 2, joint 2) breaks at 0.4 s, so its",
        "reads time out (and are retried once), and is restored at 1.1 s.",
    ],
    1_400_000,
    1_400_000,
    lambda t: {"vx": 0.04},
    directives=[(400_000, "!disconnect 7"), (1_100_000, "!reconnect 7")],
)
