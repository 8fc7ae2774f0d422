"""MCAP trial logs read back with the mcap reader: topics, schemas, counts and contents."""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest
from mcap.reader import make_reader

from plumebench.stage3_player.mcap_log import TOPICS, merge_rectangles
from plumebench.stage3_player.runner import PlumeClock, navmap_for, run_trial
from stage3_synthetic import SyntheticPlayer, make_scenario


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mcap")
    player = SyntheticPlayer(obstacle=False)
    sc = make_scenario(tmp, timeout=30.0)
    result = run_trial(sc, player, "reference", seed=7, trial_index=2, log_dir=tmp / "logs")
    with open(result.log_file, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        messages = [(schema.name, channel.topic, channel.message_encoding, schema.encoding, msg.log_time,
                     json.loads(msg.data)) for schema, channel, msg in reader.iter_messages()]
    return tmp, sc, player, result, summary, messages


def test_log_file_name_and_no_partial_files(logged):
    tmp, sc, player, result, summary, messages = logged
    files = sorted(p.name for p in (tmp / "logs").iterdir())
    assert files == ["synth_reference_t0002_s7.mcap"]


def test_topics_schemas_and_encodings(logged):
    _, _, _, _, summary, messages = logged
    topics = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    assert topics == TOPICS
    for schema in summary.schemas.values():
        assert schema.encoding == "jsonschema"
        assert json.loads(schema.data)["type"] == "object"
    assert {m[2] for m in messages} == {"json"}


def test_message_counts(logged):
    _, _, player, result, summary, messages = logged
    counts = {ch.topic: summary.statistics.channel_message_counts.get(cid, 0)
              for cid, ch in summary.channels.items()}
    n = result.n_ticks
    assert counts["/robot/pose"] == n + 1
    assert counts["/sensors/gas"] == n + 1  # 10 Hz PID at the 10 Hz control rate, plus t = 0
    assert counts["/sensors/wind"] == n + 1
    assert counts["/map/occupancy"] == 1 and counts["/scene/obstacles"] == 1
    assert counts["/trial/info"] == 2
    assert counts["/scene/goal"] == result.n_goals > 0
    # one concentration slice per plume snapshot the trial passed through
    clock = PlumeClock(player.stationary_window, result.start_offset)
    snaps = [int(np.searchsorted(player.times, clock(k / 10), side="right")) - 1 for k in range(n + 1)]
    assert counts["/gas/concentration"] == 1 + int(np.count_nonzero(np.diff(snaps)))
    assert counts["/algorithm/state"] >= int(result.time)
    assert sum(counts.values()) == len(messages)


def test_pose_and_info_contents(logged):
    _, _, _, result, _, messages = logged
    poses = [m for m in messages if m[1] == "/robot/pose"]
    assert poses[0][5]["pose"]["position"]["x"] == 8.0
    last = poses[-1][5]
    assert last["pose"]["position"]["x"] == pytest.approx(result.final_pose[0])
    assert last["timestamp"]["sec"] + last["timestamp"]["nsec"] * 1e-9 == pytest.approx(result.time)
    assert poses[-1][4] == round(result.time * 1e9)
    info = [m[5] for m in messages if m[1] == "/trial/info"]
    assert info[0]["event"] == "start" and info[0]["info"]["seed"] == 7
    assert info[1]["event"] == "end" and info[1]["info"]["stop_reason"] == result.stop_reason


def test_grids_decode_to_the_map_and_the_plume(logged):
    _, sc, player, result, _, messages = logged
    nav = navmap_for(player, sc.robot)
    nx, ny = nav.shape
    occ = next(m[5] for m in messages if m[1] == "/map/occupancy")
    assert occ["column_count"] == nx and occ["row_stride"] == 2 * nx and occ["cell_stride"] == 2
    raw = np.frombuffer(base64.b64decode(occ["data"]), dtype=np.uint8).reshape(ny, nx, 2)
    assert np.array_equal(raw[..., 0].T, nav.blocked) and np.array_equal(raw[..., 1].T, nav.inflated)

    clock = PlumeClock(player.stationary_window, result.start_offset)
    grids = [m for m in messages if m[1] == "/gas/concentration"]
    t_ns, g = grids[len(grids) // 2][4], grids[len(grids) // 2][5]
    values = np.frombuffer(base64.b64decode(g["data"]), dtype="<f4").reshape(ny, nx)
    assert g["fields"] == [{"name": "ppm", "offset": 0, "type": 7}]
    # row-major, x fastest: values[j, i] is the cell centre (x_i, y_j) at the sensor height
    i, j = 70, 30
    x = nav.origin[0] + (i + 0.5) * nav.cell_size
    y = nav.origin[1] + (j + 0.5) * nav.cell_size
    expected = player.concentration(np.array([[x, y, 0.5]]), clock(t_ns * 1e-9))[0]
    assert values[j, i] == pytest.approx(expected, rel=1e-6)
    assert values[j, i] > 0.01


def test_obstacle_cubes_cover_the_blocked_cells(logged):
    _, sc, player, _, _, messages = logged
    nav = navmap_for(player, sc.robot)
    scene = next(m[5] for m in messages if m[1] == "/scene/obstacles")
    cubes = next(e for e in scene["entities"] if e["id"] == "obstacles")["cubes"]
    area = sum(c["size"]["x"] * c["size"]["y"] for c in cubes)
    assert area == pytest.approx(nav.blocked.sum() * nav.cell_size ** 2)
    sources = next(e for e in scene["entities"] if e["id"] == "sources")["spheres"]
    assert sources[0]["pose"]["position"]["x"] == 1.0


def test_merge_rectangles_is_an_exact_disjoint_cover():
    rng = np.random.default_rng(0)
    mask = rng.random((30, 20)) < 0.4
    cover = np.zeros(mask.shape, dtype=int)
    for i0, i1, j0, j1 in merge_rectangles(mask):
        cover[i0:i1, j0:j1] += 1
    assert np.array_equal(cover, mask.astype(int))
