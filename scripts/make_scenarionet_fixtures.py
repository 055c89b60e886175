#!/usr/bin/env python3
"""Writes the small synthetic ScenarioNet fixtures of env/tests/fixtures/scenarionet/.

They cover what the real nuScenes files of shared/scenarionet_dev do not: a hand-built map
whose lane graph the tests check by hand (nuPlan style: str ids, entry/exit lanes,
neighbour lists, connectors, a traffic light with a stop point, a road-surface ring with a
hole), legacy digit-named files with lists instead of arrays and a 2 Hz log, a Waymo-style
file (float32 arrays, bool valid, int lane ids, neighbour dicts, lights with None states,
defaultdict and set metadata) inside a dataset folder with summary and mapping, and
malformed and malicious files. Run from the repository root:

    .venv/bin/python scripts/make_scenarionet_fixtures.py
"""

import collections
import os
import pickle
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent.parent / "env" / "tests" / "fixtures" / "scenarionet"


def write(path, obj):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        pickle.dump(obj, f, protocol=4)


def track(kind, pos, heading, valid, size, dtype=np.float64, as_list=False):
    t = len(pos)
    state = {
        "position": np.asarray(pos, dtype=dtype),
        "heading": np.asarray(heading, dtype=dtype),
        "velocity": np.zeros((t, 2), dtype=dtype),
        "valid": np.asarray(valid, dtype=dtype if dtype == np.float64 else bool),
        "length": np.full((t, 1), size[0], dtype=dtype),
        "width": np.full((t, 1), size[1], dtype=dtype),
        "height": np.full((t, 1), 1.5, dtype=dtype),
    }
    p = state["position"]
    v = state["velocity"]
    v[:-1] = (p[1:, :2] - p[:-1, :2]) / 0.1
    v[-1] = v[-2]
    if as_list:
        state = {k: a.tolist() for k, a in state.items()}
    return {"type": kind, "state": state, "metadata": {"type": kind}}


def metadata(t, sdc, dataset, ts=None):
    return {
        "ts": np.arange(t) * 0.1 if ts is None else ts,
        "metadrive_processed": False,
        "coordinate": "right-handed",
        "sdc_id": sdc,
        "dataset": dataset,
    }


def straight(x0, x1, y, n):
    return [[x, y] for x in np.linspace(x0, x1, n)]


def box(x0, x1, y0, y1):
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def hand_built():
    """Two lanes east (y = 3.5 left, y = 0 right) x -50..0, two connectors x 0..20, two
    lanes x 20..70, one lane west at y = -3.5; the ego drives the right lanes at 10 m/s
    from x = -40 for 8 s (81 steps)."""
    t = 81
    mf = {}

    def lane(fid, x0, x1, y, kind, entry, exit, left, right):
        mf[fid] = {
            "type": kind,
            "polyline": np.asarray(straight(x0, x1, y, 11)),
            "polygon": np.asarray(box(min(x0, x1), max(x0, x1), y - 1.75, y + 1.75)),
            "entry_lanes": entry,
            "exit_lanes": exit,
            "left_neighbor": left,
            "right_neighbor": right,
            "speed_limit_mps": 13.4,
        }

    lane("a_left", -50, 0, 3.5, "LANE_SURFACE_STREET", [], ["c_left"], [], ["a_right"])
    lane("a_right", -50, 0, 0.0, "LANE_SURFACE_STREET", [], ["c_right"], ["a_left"], [])
    lane("c_left", 0, 20, 3.5, "LANE_SURFACE_UNSTRUCTURE", ["a_left"], ["b_left"], [], [])
    lane("c_right", 0, 20, 0.0, "LANE_SURFACE_UNSTRUCTURE", ["a_right"], ["b_right"], [], [])
    lane("b_left", 20, 70, 3.5, "LANE_SURFACE_STREET", ["c_left"], [], [], ["b_right"])
    lane("b_right", 20, 70, 0.0, "LANE_SURFACE_STREET", ["c_right"], ["missing_lane"], ["b_left"], [])
    lane("o", 70, -50, -3.5, "LANE_SURFACE_STREET", [], [], [], [])
    mf["line_0"] = {"type": "ROAD_LINE_BROKEN_SINGLE_WHITE", "polyline": straight(-50, 70, 1.75, 2)}
    mf["cw_0"] = {"type": "CROSSWALK", "polygon": box(8, 12, -5.25, 5.25)}
    mf["walk_0"] = {"type": "ROAD_EDGE_SIDEWALK", "polygon": box(-50, 70, 5.25, 8)}
    ring = box(-50, 70, -5.25, 5.25)
    mf["boundary_0"] = {"type": "ROAD_LINE_SOLID_SINGLE_WHITE", "polyline": ring + [ring[0]]}
    hole = box(30, 40, -5.0, -4.5)
    mf["boundary_1"] = {"type": "ROAD_LINE_SOLID_SINGLE_WHITE", "polyline": hole + [hole[0]]}

    xs = -40 + 10 * 0.1 * np.arange(t)
    ego = track("VEHICLE", [[x, 0.0, 0.0] for x in xs], np.zeros(t), np.ones(t), (1.73, 4.08))
    lead_x = xs + 15
    lead = track("VEHICLE", [[x, 3.5, 0.0] for x in lead_x], np.zeros(t), np.ones(t), (4.5, 1.9))
    valid = np.zeros(t)
    valid[10:30] = 1
    ped = track("PEDESTRIAN", [[10.0, -5.0 + 0.1 * k, 0.0] if valid[k] else [0, 0, 0] for k in range(t)],
                np.full(t, np.pi / 2) * valid, valid, (0.5, 0.5))
    ghost = track("TRAFFIC_CONE", [[0, 0, 0]] * t, np.zeros(t), np.zeros(t), (0.5, 0.5))
    light = {
        "type": "TRAFFIC_LIGHT",
        "lane": "c_right",
        "stop_point": [0.5, 0.0],
        "state": {"object_state": ["TRAFFIC_LIGHT_RED"] * 20 + ["TRAFFIC_LIGHT_GREEN"] * (t - 20)},
        "metadata": {"type": "TRAFFIC_LIGHT"},
    }
    lost = dict(light, lane="nowhere")
    return {
        "id": "hand-built",
        "version": "synthetic",
        "length": t,
        "metadata": metadata(t, "ego", "nuplan"),
        "tracks": {"ego": ego, "lead": lead, "ped": ped, "ghost": ghost},
        "dynamic_map_states": {"c_right": light, "x": lost},
        "map_features": mf,
    }


def legacy(rate_hz):
    """A straight road with lists instead of arrays everywhere; `rate_hz` 10 or 2."""
    dt = 1.0 / rate_hz
    t = int(8 / dt) + 1
    ts = [k * dt for k in range(t)]
    xs = [5.0 * s for s in ts]
    ego = track("VEHICLE", [[x, 0.0, 0.0] for x in xs], [0.0] * t, [1.0] * t, (4.5, 1.9), as_list=True)
    del ego["state"]["velocity"]  # velocities from positions
    other = track("CYCLIST", [[x + 8, -3.0, 0.0] for x in xs], [0.0] * t, [1.0] * t, (1.8, 0.6), as_list=True)
    mf = {
        "1": {"type": "LANE_SURFACE_STREET", "polyline": [[x, 0.0, 0.0] for x in range(-10, 80, 2)]},
        "2": {"type": "LANE_SURFACE_STREET", "polyline": [[x, 0.0, 0.0] for x in range(78, 120, 2)]},
        "3": {"type": "ROAD_EDGE_BOUNDARY", "polyline": [(x, 2.0) for x in range(-10, 120, 10)]},
        "4": {"type": "ROAD_EDGE_BOUNDARY", "polyline": [(x, -2.0) for x in range(-10, 120, 10)]},
    }
    md = metadata(t, "ego", "legacy", ts=ts)
    return {"id": f"legacy-{rate_hz}hz", "version": "old", "length": t, "metadata": md,
            "tracks": {"ego": ego, "7": other}, "dynamic_map_states": {}, "map_features": mf}


def waymo():
    """Waymo style: float32, bool valid, int ids, neighbour dicts, widths, lights."""
    t = 91
    f4 = np.float32
    xs = 100.0 + 8.0 * 0.1 * np.arange(t)
    ego = track("VEHICLE", [[x, 50.0, 1.0] for x in xs], np.zeros(t), np.ones(t, bool), (4.8, 2.1), dtype=f4)
    ego["state"]["valid"] = np.ones(t, dtype=bool)
    ego["state"]["valid"][:3] = False
    ego["state"]["position"][:3] = 0
    car = track("VEHICLE", [[x + 20, 53.5, 1.0] for x in xs], np.zeros(t), np.ones(t, bool), (4.5, 2.0), dtype=f4)
    car["state"]["valid"] = np.ones(t, dtype=bool)

    def lane(y, x0, x1, entry, exit, left=()):
        n = 20
        return {
            "type": "LANE_SURFACE_STREET",
            "polyline": np.asarray([[x, y, 1.0] for x in np.linspace(x0, x1, n)], dtype=f4),
            "entry_lanes": list(entry),
            "exit_lanes": list(exit),
            "left_neighbor": [{"feature_id": str(i), "self_start_index": "0", "self_end_index": "19",
                               "neighbor_start_index": "0", "neighbor_end_index": "19", "boundaries": []}
                              for i in left],
            "right_neighbor": [],
            "width": np.full((n, 2), 1.8, dtype=f4),
            "speed_limit_mph": 25.0,
            "speed_limit_kmh": 40.2,
            "interpolating": False,
        }

    mf = {
        "101": lane(50.0, 90, 150, [], [103], left=[102]),
        "102": lane(53.5, 90, 150, [], [104]),
        "103": lane(50.0, 150, 200, [101], []),
        "104": lane(53.5, 150, 200, [102], []),
        "201": {"type": "ROAD_EDGE_BOUNDARY", "polyline": np.asarray([[90, 48, 1], [200, 48, 1]], dtype=f4)},
        "301": {"type": "STOP_SIGN", "lane": [101], "position": np.asarray([150, 50, 1], dtype=f4)},
        "401": {"type": "SPEED_BUMP", "polygon": np.asarray(box(120, 121, 48, 55), dtype=f4)},
    }
    states = ["LANE_STATE_STOP"] * 30 + [None] * 5 + ["LANE_STATE_ARROW_GO"] * (t - 35)
    lights = {
        "103": {"type": "TRAFFIC_LIGHT", "lane": 103, "stop_point": np.asarray([150.5, 50, 1], dtype=f4),
                "state": {"object_state": states}, "metadata": {"type": "TRAFFIC_LIGHT"}},
    }
    md = metadata(t, "51", "waymo", ts=(np.arange(t) * 0.1 + 1e-5 * np.sin(np.arange(t))).astype(f4))
    md["coordinate"] = "waymo"
    md["current_time_index"] = 10
    md["number_summary"] = {"object_types": {"VEHICLE"},
                            "num_moving_objects_each_type": collections.defaultdict(int, {"VEHICLE": 2})}
    return {"id": "abc123", "version": "v1.2", "length": t, "metadata": md,
            "tracks": {"51": ego, "7": car}, "dynamic_map_states": lights, "map_features": mf}


class Pwn:
    """Unpickling this runs os.system: the reader must refuse it."""

    def __reduce__(self):
        return (os.system, ("echo pwned",))


def main():
    write(OUT / "sd_synthetic_v0_hand-built.pkl", hand_built())
    write(OUT / "legacy" / "0.pkl", legacy(10))
    write(OUT / "legacy" / "1.pkl", legacy(2))
    (OUT / "legacy" / "notes.txt").write_text("not a scenario file: the listing skips it\n")
    write(OUT / "legacy" / "summary_old.pkl", {"not": "a scenario file name"})
    d = OUT / "dataset"
    write(d / "part0" / "sd_waymo_v1.2_abc123.pkl", waymo())
    write(d / "dataset_summary.pkl", {"sd_waymo_v1.2_abc123.pkl": {"id": "abc123"}})
    write(d / "dataset_mapping.pkl", {"sd_waymo_v1.2_abc123.pkl": "part0"})
    bad = OUT / "bad"
    s = hand_built()
    del s["tracks"]["lead"]["state"]["heading"]
    write(bad / "sd_missing_heading.pkl", s)
    s = hand_built()
    s["tracks"]["lead"]["state"]["position"] = s["tracks"]["lead"]["state"]["position"][:-1]
    write(bad / "sd_wrong_shape.pkl", s)
    s = hand_built()
    s["tracks"]["lead"]["state"]["position"][5, 0] = np.nan
    write(bad / "sd_nan.pkl", s)
    s = hand_built()
    s["tracks"]["lead"]["type"] = "SPACESHIP"
    write(bad / "sd_unknown_type.pkl", s)
    write(bad / "sd_os_system.pkl", {"id": "x", "payload": Pwn()})
    whole = pickle.dumps(hand_built(), protocol=4)
    (bad / "sd_truncated.pkl").write_bytes(whole[: len(whole) // 2])
    for p in sorted(OUT.rglob("*")):
        if p.is_file():
            print(p.relative_to(OUT), p.stat().st_size)


if __name__ == "__main__":
    main()
