"""Rerun recordings of simulated runs: ``gapsim.record(...)`` and ``python -m gapsim.recording``.

The runs come as replays (``gapsim-replay/1``), which ``gapsim simulate --record DIR``
writes, one ``SCENARIO.json`` per scenario. One recording holds one scenario: its map and
the logged expert once, and each given run (several trackers of the same scenario, say)
side by side under ``runs/LABEL``, on the simulation clock (timeline ``sim_time``, in
seconds, and ``iteration``):

- ``map/lanes``, ``map/connectors``, ``map/boundaries``, ``map/drivable``,
  ``map/crosswalks`` (static), ``map/lights/I`` (the controlled connectors, coloured by
  the light's state at each iteration);
- ``expert/path`` (static) and ``expert/box``;
- ``runs/LABEL/ego/box``, ``runs/LABEL/ego/path`` (so far), ``runs/LABEL/plan``,
  ``runs/LABEL/agents/KIND`` (boxes), and the scalars ``runs/LABEL/ego/speed``,
  ``runs/LABEL/tracking_error`` and ``runs/LABEL/metrics/NAME`` (each CLS metric's series;
  its score is in the recording's text ``runs/LABEL/scores``).

Rerun is an optional dependency: ``pip install ./python_bindings[viewer]``. Open a
recording with ``rerun FILE.rrd`` (the viewer of the ``rerun-sdk`` package).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

#: The replay format this module reads.
REPLAY_FORMAT = "gapsim-replay/1"

_COLORS = {
    "ego": (214, 39, 40),
    "expert": (110, 110, 110),
    "plan": (31, 119, 180),
    "vehicle": (31, 119, 180),
    "pedestrian": (148, 103, 189),
    "bicycle": (44, 160, 44),
    "static_object": (127, 127, 127),
    "lane": (160, 160, 160),
    "connector": (190, 190, 190),
    "boundary": (120, 120, 120),
    "drivable": (200, 200, 200),
    "crosswalk": (240, 240, 240),
    "green": (44, 160, 44),
    "yellow": (255, 187, 0),
    "red": (214, 39, 40),
    "unknown": (200, 200, 200),
}


def _rerun() -> Any:
    try:
        import rerun
    except ImportError as e:  # pragma: no cover - the project's venv has rerun-sdk
        raise ImportError("gapsim.record needs Rerun: pip install ./python_bindings[viewer]") from e
    return rerun


class EnvLogger:
    """Logs gymnasium env steps to a Rerun recording (``render_mode="rerun"`` of
    :class:`gapsim.TrackingEnv` and :class:`gapsim.TrackingVectorEnv`): for each logged env
    ``i`` of the raw env, with ``E = entities[i]``, the top-down view (JPEG) as ``E/view``
    and the scalars ``E/reward``, ``E/speed``, ``E/action/accel`` and
    ``E/action/steering_rate``, on the timelines ``env_step`` (steps since the env was
    made) and ``episode`` (that env's episode index).

    ``recording``: a ``rerun.RecordingStream``, or ``None`` for a new one that spawns the
    viewer.
    """

    def __init__(
        self,
        raw: Any,
        entities: dict[int, str],
        recording: Any,
        render_size: tuple[int, int],
        pixels_per_meter: float,
    ) -> None:
        self._rr = _rerun()
        if recording is None:
            recording = self._rr.RecordingStream("gapsim-env")
            recording.spawn()
        self.recording = recording
        self._raw = raw
        self._entities = dict(entities)
        self._size = render_size
        self._ppm = pixels_per_meter
        self._same_step = raw.autoreset_mode == "SameStep"
        self._step = 0
        self._episodes = {i: -1 for i in self._entities}
        self._ended = {i: False for i in self._entities}

    def reset(self, envs: Any = None) -> None:
        """Logs the first state of a new episode of each env of the boolean mask
        ``envs`` (all when ``None``)."""
        for i in self._entities:
            if envs is None or envs[i]:
                self._episodes[i] += 1
                self._ended[i] = False
                self._log(i, None, None)

    def step(self, rewards: Any, actions: Any, dones: Any) -> None:
        """Logs the state after a step: ``rewards``, ``actions`` and ``dones`` (terminated
        or truncated) per env. A new episode's first state is counted in the episode it
        begins: with next-step autoreset the step after the end, with same-step autoreset
        the ending step itself."""
        self._step += 1
        for i in self._entities:
            done = bool(dones[i])
            if done if self._same_step else self._ended[i]:
                self._episodes[i] += 1
            self._ended[i] = done
            self._log(i, float(rewards[i]), actions[i])

    def _log(self, i: int, reward: float | None, action: Any) -> None:
        rr, rec, entity = self._rr, self.recording, self._entities[i]
        rec.set_time("env_step", sequence=self._step)
        rec.set_time("episode", sequence=self._episodes[i])
        h, w = self._size
        frame = self._raw.render(i, width=w, height=h, pixels_per_meter=self._ppm)
        rec.log(f"{entity}/view", rr.Image(frame).compress(jpeg_quality=85))
        state = self._raw.ego_state(i)
        rec.log(f"{entity}/speed", rr.Scalars(float(math.hypot(state["vx"], state["vy"]))))
        if reward is not None:
            rec.log(f"{entity}/reward", rr.Scalars(reward))
        if action is not None:
            accel, steering_rate = (min(max(float(v), -1.0), 1.0) for v in action)
            rec.log(f"{entity}/action/accel", rr.Scalars(accel))
            rec.log(f"{entity}/action/steering_rate", rr.Scalars(steering_rate))


def box_corners(x: float, y: float, heading: float, length: float, width: float) -> list[list[float]]:
    """The closed outline (5 points) of a box centred at (x, y) with that heading."""
    c, s = math.cos(heading), math.sin(heading)
    corners = [(length / 2, width / 2), (length / 2, -width / 2), (-length / 2, -width / 2), (-length / 2, width / 2)]
    points = [[x + u * c - v * s, y + u * s + v * c] for u, v in corners]
    return points + [points[0]]


def load_replay(replay: str | os.PathLike[str] | dict[str, Any]) -> dict[str, Any]:
    """A replay from a file written by ``gapsim simulate --record`` (or the dict itself),
    checked for its format."""
    if isinstance(replay, dict):
        data, what = replay, "replay"
    else:
        what = str(replay)
        try:
            data = json.loads(Path(replay).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"{what}: cannot read a replay: {e}") from e
    if not isinstance(data, dict) or data.get("format") != REPLAY_FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"{what}: format {got!r}, expected {REPLAY_FORMAT!r} (gapsim simulate --record)")
    return data


def _label(replay: dict[str, Any], taken: set[str]) -> str:
    base = replay["labels"]["tracker"].replace("/", "_").replace(":", "_") or "run"
    label, k = base, 2
    while label in taken:
        label, k = f"{base}-{k}", k + 1
    taken.add(label)
    return label


def record(
    replays: Sequence[str | os.PathLike[str] | dict[str, Any]],
    path: str | os.PathLike[str],
    labels: Sequence[str] | None = None,
) -> Path:
    """Writes one Rerun recording (``path``, .rrd) of one scenario's runs, side by side.

    ``replays``: replay files (``gapsim simulate --record``) or their dicts, all of the same
    scenario; ``labels``: the name of each run in the recording (default: its tracker).
    Returns the path.
    """
    rr = _rerun()
    runs = [load_replay(r) for r in replays]
    if not runs:
        raise ValueError("record: no replays")
    scenario = runs[0]["scenario"]
    for r in runs[1:]:
        if r["scenario"] != scenario:
            raise ValueError(f"record: replays of {scenario!r} and {r['scenario']!r}: one scenario per recording")
    if labels is not None and len(labels) != len(runs):
        raise ValueError(f"record: {len(labels)} labels for {len(runs)} replays")
    taken: set[str] = set()
    names = list(labels) if labels is not None else [_label(r, taken) for r in runs]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("gapsim", recording_id=scenario)
    rec.save(str(path), default_blueprint=_blueprint(names, runs[0]))
    first = runs[0]
    _log_map(rr, rec, first)
    expert = first["expert"]
    rec.log("expert/path", rr.LineStrips2D([list(zip(expert["x"], expert["y"]))], colors=[_COLORS["expert"]]), static=True)
    for name, run in zip(names, runs):
        scores = "\n".join(f"{m['name']}: {m['score']:.4f}" for m in run["metrics"])
        config = ", ".join(f"{k} {v}" for k, v in run["labels"].items())
        rec.log(
            f"runs/{name}/scores",
            rr.TextDocument(f"{config}\n\nscore {run['score']:.4f}\n{scores}"),
            static=True,
        )
    frames = max(len(r["ego"]["x"]) for r in runs)
    for k in range(frames):
        rec.set_time("iteration", sequence=k)
        rec.set_time("sim_time", duration=k * first["dt_s"])
        if k < len(expert["x"]):
            corners = box_corners(expert["x"][k], expert["y"][k], expert["heading"][k], *first["ego_size"])
            rec.log("expert/box", rr.LineStrips2D([corners], colors=[_COLORS["expert"]]))
        for i, light in enumerate(first["lights"]):
            state = light["states"][min(k, len(light["states"]) - 1)]
            strips = [first["map"]["lanes"][j]["baseline"] for j in light["lanes"] if j < len(first["map"]["lanes"])]
            rec.log(f"map/lights/{i}", rr.LineStrips2D(strips, colors=[_COLORS.get(state, _COLORS["unknown"])], radii=0.3))
        for name, run in zip(names, runs):
            _log_iteration(rr, rec, name, run, k)
    rec.flush()
    del rec
    return path


#: The metrics plotted together in the viewer's layout.
_METRIC_GROUPS = {
    "multipliers (series)": (
        "no_ego_at_fault_collisions",
        "drivable_area_compliance",
        "driving_direction_compliance",
    ),
    "progress along the expert route [m]": ("ego_progress_along_expert_route",),
    "time to collision [s]": ("time_to_collision_within_bound",),
    "speed above the limit, comfort": ("speed_limit_compliance", "ego_is_comfortable"),
}


def _blueprint(names: Sequence[str], replay: dict[str, Any]) -> Any:
    """The viewer's layout: the scene (map, expert, every run) large on the left; the ego
    speed, tracking error and metric series of every run, and their scores, on the right."""
    import rerun.blueprint as rrb

    scene = ["+ /map/**", "+ /expert/**"]
    for n in names:
        scene += [f"+ /runs/{n}/ego/box", f"+ /runs/{n}/ego/path", f"+ /runs/{n}/plan", f"+ /runs/{n}/agents/**"]
    plots = [
        rrb.TimeSeriesView(name="ego speed [m/s]", contents=[f"+ /runs/{n}/ego/speed" for n in names]),
        rrb.TimeSeriesView(name="tracking error [m]", contents=[f"+ /runs/{n}/tracking_error" for n in names]),
    ]
    for title, metrics in _METRIC_GROUPS.items():
        contents = [f"+ /runs/{n}/metrics/{m}" for n in names for m in metrics]
        plots.append(rrb.TimeSeriesView(name=title, contents=contents))
    scores = rrb.Tabs(*[rrb.TextDocumentView(name=f"{n} scores", origin=f"/runs/{n}/scores") for n in names])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name=replay["scenario"], origin="/", contents=scene),
            rrb.Vertical(*plots, scores),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _log_map(rr: Any, rec: Any, replay: dict[str, Any]) -> None:
    lanes = replay["map"]["lanes"]
    for kind in ("lane", "connector"):
        strips = [lane["baseline"] for lane in lanes if lane["kind"] == kind]
        if strips:
            rec.log(f"map/{kind}s", rr.LineStrips2D(strips, colors=[_COLORS[kind]]), static=True)
    edges = [side for lane in lanes if lane["kind"] == "lane" for side in (lane["left"], lane["right"])]
    if edges:
        rec.log("map/boundaries", rr.LineStrips2D(edges, colors=[_COLORS["boundary"]]), static=True)
    for key, color in (("drivable", "drivable"), ("crosswalks", "crosswalk")):
        polygons = [p + p[:1] for p in replay["map"][key] if p]
        if polygons:
            rec.log(f"map/{key}", rr.LineStrips2D(polygons, colors=[_COLORS[color]]), static=True)


def _log_iteration(rr: Any, rec: Any, name: str, run: dict[str, Any], k: int) -> None:
    ego = run["ego"]
    if k >= len(ego["x"]):
        return
    root = f"runs/{name}"
    rec.log(f"{root}/ego/box", rr.LineStrips2D([box_corners(ego["x"][k], ego["y"][k], ego["heading"][k], *run["ego_size"])], colors=[_COLORS["ego"]]))
    rec.log(f"{root}/ego/path", rr.LineStrips2D([list(zip(ego["x"][: k + 1], ego["y"][: k + 1]))], colors=[_COLORS["ego"]]))
    rec.log(f"{root}/ego/speed", rr.Scalars(run["ego_speed"][k]))
    if k < len(run["plans"]) and len(run["plans"][k]) > 1:
        rec.log(f"{root}/plan", rr.LineStrips2D([run["plans"][k]], colors=[_COLORS["plan"]]))
    if k < len(run["tracking_error"]) and run["tracking_error"][k] is not None:
        rec.log(f"{root}/tracking_error", rr.Scalars(run["tracking_error"][k]))
    boxes: dict[str, list[list[list[float]]]] = {}
    for agent in run["agents"]:
        t = agent["track"]
        if agent["valid"][k]:
            corners = box_corners(t["x"][k], t["y"][k], t["heading"][k], *agent["size"])
            boxes.setdefault(agent["kind"], []).append(corners)
    for kind in ("vehicle", "pedestrian", "bicycle", "static_object"):
        rec.log(f"{root}/agents/{kind}", rr.LineStrips2D(boxes.get(kind, []), colors=[_COLORS[kind]]))
    for metric in run["metrics"]:
        series = metric["series"]
        if k < len(series) and series[k] is not None:
            rec.log(f"{root}/metrics/{metric['name']}", rr.Scalars(series[k]))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m gapsim.recording REPLAY.json... --out FILE.rrd`` or ``--dir RECORD --out DIR``."""
    p = argparse.ArgumentParser(prog="python -m gapsim.recording", description=__doc__.split("\n")[0])
    p.add_argument("replays", nargs="*", help="replays of one scenario (gapsim simulate --record), side by side")
    p.add_argument("--dir", help="a simulate --record folder: one recording per scenario, into --out")
    p.add_argument("--out", required=True, help="the .rrd file (or, with --dir, the folder of them)")
    p.add_argument("--labels", help="comma-separated names of the runs (default: their trackers)")
    a = p.parse_args(argv)
    if a.dir:
        files = sorted(Path(a.dir).glob("*.json"))
        if not files:
            p.error(f"--dir {a.dir}: no replays (*.json)")
        for f in files:
            record([f], Path(a.out) / f"{f.stem}.rrd")
        print(f"wrote {len(files)} recordings into {a.out}")
        return 0
    if not a.replays:
        p.error("give replay files, or --dir")
    labels = a.labels.split(",") if a.labels else None
    print(f"wrote {record(a.replays, a.out, labels)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
