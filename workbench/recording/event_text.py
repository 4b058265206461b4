"""One line per event for the recording's log view: what the event changed, in words."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any


def _number(value: Any) -> str:
    return f"{float(value):.2f}"


def _move(args: Mapping) -> str:
    if "z" in args:  # a 3D frame: position and quaternion
        q = ", ".join(_number(v) for v in args.get("quaternion", ()))
        return (
            f"{args['name']} moved to ({_number(args['x'])}, {_number(args['y'])}, {_number(args['z'])}), "
            f"rotation (qw, qx, qy, qz) ({q})"
        )
    return (
        f"{args['name']} moved to ({_number(args['x'])}, {_number(args['y'])}), "
        f"yaw {math.degrees(float(args['yaw'])):.0f} deg"
    )


def _observed(args: Mapping) -> str:
    return f"{args['name']} {'observed' if args['flag'] else 'not observed'}"


def _window(args: Mapping) -> str:
    return f"{args['name']} observed from {_number(args['t0'])} s to {_number(args['t1'])} s only"


def _refit(args: Mapping) -> str:
    settings = ", ".join(f"{k}={v}" for k, v in args.items())
    return f"model refitted ({settings})" if settings else "model refitted"


def _select(args: Mapping) -> str:
    ks = list(args.get("k_range", ()))
    span = f"{ks[0]}..{ks[-1]}" if ks else "?"
    return f"model size chosen by BIC among K = {span}"


def _cross_validate(args: Mapping) -> str:
    ks = list(args.get("k_range", ()))
    span = f"{ks[0]}..{ks[-1]}" if ks else "?"
    folds = args.get("folds", "loo")
    how = "leaving one demonstration out" if folds == "loo" else f"over {folds} folds"
    return f"model size cross-validated among K = {span}, {how}"


def _taught(args: Mapping) -> str:
    samples = args.get("samples") or []
    span = f", {_number(samples[-1][0])} s" if samples and samples[-1] else ""
    hidden = sorted(n for n, flags in (args.get("available") or {}).items() if not all(flags))
    missing = f", {', '.join(hidden)} missing for part of it" if hidden else ""
    return f"a demonstration taught ({len(samples)} steps{span}{missing}); the model refitted"


def _robot(args: Mapping) -> str:
    controller = args.get("controller", "spring_damper")
    return f"robot run started ({controller.replace('_', '-')})"


def _robot_stop(args: Mapping) -> str:
    done = "completed" if args.get("completed") else "stopped"
    return f"robot run {done} after {args.get('steps', '?')} control steps"


_DESCRIBE: dict[str, Callable[[Mapping], str]] = {
    "add_demonstration": _taught,
    "remove_demonstration": lambda a: f"demonstration {int(a['index']) + 1} removed; the model refitted",
    "start_robot": _robot,
    "stop_robot": _robot_stop,
    "play": lambda a: "playback started",
    "pause": lambda a: f"playback paused at {_number(a['t'])} s" if "t" in a else "playback paused",
    "set_novelty_gate": lambda a: (
        f"novel placement {'closes' if a.get('flag') else 'does not close'} the gate"
    ),
    "move_frame": _move,
    "set_observed": _observed,
    "set_remember": lambda a: (
        f"{a['name']} {'remembered' if a['flag'] else 'dropped (the paper)'} when not seen"
    ),
    "set_fill_gaps": lambda a: (
        f"fill gaps before training {'on' if a['flag'] else 'off'}; the model refitted"
    ),
    "set_observation_window": _window,
    "set_time": lambda a: f"time slider at {_number(a['t'])} s",
    "set_confidence_threshold": lambda a: f"confidence threshold log10 |Σ⁻¹| = {_number(a['log10_value'])}",
    "refit": _refit,
    "reset": lambda a: "reset: default poses, all frames observed, the model refitted",
    "load_demonstrations": lambda a: f"demonstrations loaded from {a.get('path')}",
    "select_model_size": _select,
    "cross_validate_model_size": _cross_validate,
    "undo": lambda a: f"the last change ({a['undoes']}) undone",
}


def describe(seq: int, name: str, args: Mapping, gated: float | None = None) -> str:
    """The log line of event ``seq``: ``"#3 move_frame: dust_1 moved to (0.52, 0.18), yaw 23 deg"``.

    Parameters
    ----------
    seq, name, args : the event (``seq < 0``: the start of the recording)
    gated : seconds of the reproduction the confidence gate holds the robot, if it changed
    """
    if seq < 0:
        text = "recording started"
    else:
        try:
            text = f"#{seq} {name}: {_DESCRIBE[name](args)}"
        except (KeyError, TypeError, ValueError, IndexError):  # an event this version can't word
            text = f"#{seq} {name} {dict(args)}"
    if gated is not None:
        text += f"; robot waits (gate) {gated:.1f} s" if gated > 0 else "; the gate is open"
    return text
