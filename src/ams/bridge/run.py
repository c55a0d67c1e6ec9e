"""The controller's real-time loop on DDS: `ams deploy` and `ams bench deploy`."""

from __future__ import annotations

import contextlib
import json
import select
import signal
import sys
import time
from pathlib import Path

import numpy as np

from ams.atomic import write_text_atomic
from ams.bridge import protocol
from ams.bridge.controller import Controller, DeployConfig, Phase
from ams.deploy.policy_file import load_policy_file
from ams.motion.clip import Clip
from ams.robot import load_robot


@contextlib.contextmanager
def _keys(enabled: bool):
    """Single key presses from a terminal, without Enter (nothing when not a terminal)."""
    if not enabled or not sys.stdin.isatty():
        yield lambda: None
        return
    import termios
    import tty

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    tty.setcbreak(fd)

    def read() -> str | None:
        ready, _, _ = select.select([sys.stdin], [], [], 0)
        return sys.stdin.read(1).lower() if ready else None

    try:
        yield read
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


LATE_FACTOR = 1.5  # a command period longer than this × the control period is late


def percentiles_ms(values: list[float]) -> dict[str, float]:
    """Median, p99 and the worst: a single stall of several periods is what drops a
    balancing robot, and p99 of a few hundred ticks does not show it."""
    if not values:
        return {"p50_ms": float("nan"), "p99_ms": float("nan"), "max_ms": float("nan")}
    v = np.array(values) * 1000
    return {"p50_ms": float(np.percentile(v, 50)), "p99_ms": float(np.percentile(v, 99)),
            "max_ms": float(v.max())}


def run_deploy(policy_path: Path, clip: Clip | None, cfg: DeployConfig,
               max_s: float | None = None, progress=print) -> dict:
    """Run the controller until done, a key q, a signal or ``max_s``; the summary."""
    from ams.bridge import messages

    policy = load_policy_file(policy_path)
    robot = load_robot(policy.robot)
    ctl = Controller(policy, robot, clip, cfg)  # refuses a mismatched policy before any I/O
    link = messages.Link(cfg.domain, cfg.interface, protocol.LOWCMD_TOPIC, messages.LowCmd_,
                         protocol.LOWSTATE_TOPIC, messages.LowState_)
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    period = policy.control_period_s
    compute, sends, receipts, ages = [], [], [], []
    state = None

    def take_states() -> None:
        """Measure every state that has arrived, each stamped with its own arrival (the
        watchdog's age and the base-state filter's time steps are the states' own)."""
        nonlocal state
        for message in link.take():
            arrived = time.monotonic()
            measured = ctl.measure(messages.state_from_message(message), arrived)
            if measured is not None:
                state = measured
                receipts.append(arrived)

    started = time.monotonic()
    deadline = started
    phase = ctl.phase
    progress(f"deploy {policy_path.name} on {robot.name}: domain {cfg.domain}, "
             f"{cfg.interface}, motor map {cfg.motor_map}"
             + ("" if cfg.auto_start else "; keys: s start, p policy, d damping, q quit"))
    with _keys(not cfg.auto_start) as key:
        while not stop["now"] and ctl.phase != Phase.DONE:
            begun = time.monotonic()
            take_states()  # what came since the wait below (usually nothing)
            now = time.monotonic()
            if state is not None:
                ages.append(now - state.time)
            pressed = key()
            if pressed:
                ctl.request(pressed, now, state)
            if state is None and now - started > cfg.wait_state_s:
                ctl.enter(Phase.DONE, now, f"no state within {cfg.wait_state_s:g} s")
                break
            link.write(messages.cmd_to_message(ctl.tick(now, state)))
            ctl.events.commands += 1
            sends.append(time.monotonic())
            compute.append(sends[-1] - begun)
            if ctl.phase != phase:
                phase = ctl.phase
                progress(f"{now - started:6.2f} s  {phase.value}: "
                         f"{ctl.events.transitions[-1][2]}")
            if max_s is not None and now - started > max_s:
                break
            deadline += period
            if deadline < time.monotonic():
                deadline = time.monotonic()
            # Until the next tick, states are taken as they arrive (~4 of 200 Hz a period,
            # ~1 ms each to deserialise and check), so a tick handles only the newest:
            # what lay between a state and its command was that whole backlog.
            while (pause := deadline - time.monotonic()) > 0:
                link.wait(pause)
                take_states()
    e = ctl.events
    elapsed = time.monotonic() - started
    summary = {
        "policy": str(policy_path), "clip": clip.name if clip is not None else None,
        "phase": ctl.phase.value, "fault": e.fault, "transitions": e.transitions,
        "frames_run": ctl.frame, "crc_dropped": e.crc_dropped, "states": e.states,
        "filtered_states": e.filtered,
        "commands": e.commands, "seconds": elapsed,
        "command_hz": e.commands / max(elapsed, 1e-9),
        "state_hz": _rate(receipts), "loop": percentiles_ms(compute),
        "state_age": percentiles_ms(ages),
        "command_period": percentiles_ms(list(np.diff(sends))),
        "late_commands": late_commands(sends, period),
        "yaw": e.yaw, "policy_ticks": e.policy_ticks,
    }
    if cfg.log is not None:
        write_text_atomic(cfg.log, json.dumps(summary) + "\n")
    return summary


def late_commands(sends: list[float], period: float) -> int:
    """Commands sent more than half a period late: the robot held the last targets that
    much longer (on a shared CPU, the cause of most falls that sim2sim does not show)."""
    return int(np.count_nonzero(np.diff(sends) > LATE_FACTOR * period)) if sends else 0


def _rate(times: list[float]) -> float:
    return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 else 0.0
