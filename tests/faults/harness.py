"""The fault matrix's harness: `seabotd --sim --speed max` run in-process, end to end.

Each run writes its config and mission to TOML files, runs the real command line on
virtual time, and reads every message back from the MCAP log it wrote, so a test sees
the exit code, what the operator sees on stderr, and the whole recorded run.

Used by the tests in this folder (through the `simulate` fixture of its conftest.py) and
by `bench/faults.py`, as `tests.faults.harness`.
"""

from __future__ import annotations

import bisect
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from mcap.reader import make_reader

from seabotd.cli import main
from seabotd.recorder import read_messages

TWO_STOPS: dict[str, Any] = {  # 2 m then 5 m at 0.04 m/s, 10 min each (the demo's stops)
    "version": 1,
    "start": "now",
    "waypoint": [
        {"depth_m": 2.0, "duration_s": 600, "limit_velocity_m_s": 0.04},
        {"depth_m": 5.0, "duration_s": 600, "limit_velocity_m_s": 0.04},
    ],
}
SHORT: dict[str, Any] = {
    "version": 1,
    "start": "now",
    "waypoint": [{"depth_m": 2.0, "duration_s": 300}],
}


def _toml_value(value: Any) -> str:
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


def to_toml(data: dict[str, Any]) -> str:
    """Enough TOML for configs and missions: scalars, tables, arrays of tables."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict | list)]
    for key, value in data.items():
        if isinstance(value, dict):
            lines.append(f"[{key}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in value.items()]
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            for row in value:
                lines.append(f"[[{key}]]")
                lines += [f"{k} = {_toml_value(v)}" for k, v in row.items()]
        elif isinstance(value, list):
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


@dataclass
class Run:
    code: int
    stderr: str
    messages: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    mcap_complete: bool = False

    def topic(self, name: str) -> list[dict[str, Any]]:
        return self.messages.get(name, [])

    @property
    def truth(self) -> list[dict[str, Any]]:
        return self.topic("sim/truth")

    @property
    def estimates(self) -> list[dict[str, Any]]:
        return self.topic("depth_estimate")

    @property
    def end_s(self) -> float:
        return self.truth[-1]["time_s"]

    @property
    def max_true_depth_m(self) -> float:
        return max(t["depth_m"] for t in self.truth)

    @property
    def failure_line(self) -> str:
        lines = [ln for ln in self.stderr.splitlines() if "mission failed" in ln]
        return lines[-1] if lines else ""

    def emergency_at(self) -> float | None:
        return next((s["time_s"] for s in self.topic("safety_status") if s["emergency"]), None)

    def modes(self, start_s: float = -math.inf, end_s: float = math.inf) -> set[str]:
        return {c["mode"] for c in self.topic("piston_command") if start_s <= c["time_s"] < end_s}

    def true_depth_at(self, time_s: float) -> float:
        """The truth (published every 0.2 s), interpolated."""
        times = self._times()
        truth = self.truth
        i = bisect.bisect_left(times, time_s)
        if i <= 0:
            return truth[0]["depth_m"]
        if i >= len(times):
            return truth[-1]["depth_m"]
        a, b = truth[i - 1], truth[i]
        w = (time_s - a["time_s"]) / (b["time_s"] - a["time_s"])
        return a["depth_m"] + w * (b["depth_m"] - a["depth_m"])

    def _times(self) -> list[float]:
        cached: list[float] | None = getattr(self, "_cached_times", None)
        if cached is None:
            cached = [t["time_s"] for t in self.truth]
            self._cached_times = cached
        return cached

    def lying_estimates(self) -> list[tuple[float, float, float]]:
        """(time, error, sigma) of every valid estimate more than 3 sigma or 0.2 m off.

        The sensor measures the depth of its port, which is 0 m while the float rests
        with its top a few cm out of the water: the truth is clamped at 0 for that. Half
        a centimetre is allowed for the truth's own 0.2 s sampling.
        """
        bad = []
        for e in self.estimates:
            if not e["valid"]:
                continue
            err = e["depth_m"] - max(0.0, self.true_depth_at(e["time_s"]))
            sigma = math.sqrt(max(e["depth_var_m2"], 0.0))
            if abs(err) > min(3.0 * sigma + 0.005, 0.2):
                bad.append((e["time_s"], err, sigma))
        return bad

    def surfaced_while_deep(self, depth_m: float = 1.0) -> list[tuple[float, float, str]]:
        """(time, true depth, how) of every `safety_status` that said the float was up
        while it was more than `depth_m` deep."""
        return [
            (s["time_s"], self.true_depth_at(s["time_s"]), s["confirmed_by"])
            for s in self.topic("safety_status")
            if s["surfaced"] and self.true_depth_at(s["time_s"]) > depth_m
        ]


def fault(
    device: str, kind: str, start_s: float, duration_s: float | None = None
) -> dict[str, Any]:
    row: dict[str, Any] = {"device": device, "kind": kind, "start_s": start_s}
    if duration_s is not None:
        row["duration_s"] = duration_s
    return row


class Output(Protocol):
    """What a capture returns: the text written to stdout and stderr since the last one."""

    @property
    def out(self) -> str: ...

    @property
    def err(self) -> str: ...


class Capture(Protocol):
    """pytest's `capsys`, or anything that reads what was written like it."""

    def readouterr(self) -> Output: ...


def simulator(root: Path, capture: Capture) -> Callable[[dict[str, Any], dict[str, Any]], Run]:
    """A function that runs the CLI on a config and a mission, each run in its own folder
    under `root`, its output read through `capture`."""
    count = [0]

    def run(config: dict[str, Any], mission: dict[str, Any]) -> Run:
        count[0] += 1
        folder = root / f"run{count[0]}"
        folder.mkdir()
        cfg_path, mission_path = folder / "config.toml", folder / "mission.toml"
        cfg_path.write_text(to_toml(config))
        mission_path.write_text(to_toml(mission))
        capture.readouterr()
        code = main(
            [
                "--sim",
                "--speed",
                "max",
                "--no-progress",
                "--config",
                str(cfg_path),
                "--mission",
                str(mission_path),
                "--log-dir",
                str(folder / "logs"),
            ]
        )
        out = capture.readouterr()
        result = Run(code, out.err)
        logs = sorted((folder / "logs").glob("*.mcap"))
        assert len(logs) == 1, out
        with open(logs[0], "rb") as f:
            result.mcap_complete = make_reader(f).get_summary() is not None
        for topic, _, fields in read_messages(logs[0]):
            result.messages.setdefault(topic.split("/", 2)[2], []).append(fields)
        return result

    return run
