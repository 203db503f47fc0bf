"""Semi-known missions: the navigator binding flies nav_core's rule, the generated missions keep
their promises, and ``python -m train eval-mission`` runs end to end (the real entry point, one
short mission per system, the shipped models and the release ``flightd`` planning)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from train.common import RELEASE_BIN


def test_navigator_follows_an_acceptable_path_action_and_hands_over_when_it_is_not(quadsim_required):
    import quadsim

    nav = quadsim.Navigator((0.0, 20.0), [(0.0, 0.0), (0.0, 20.0)], q_tolerance=1.0)
    east = math.pi / 2
    d = nav.decide((0.0, 1.0), east, [10.0, 9.5, 9.0, 8.0, 8.0])
    assert (d["action"], d["mode"], d["event"]) == (0, "follow", None)
    d = nav.decide((0.0, 1.5), east, [5.0, 8.0, 1.0, 7.5, 1.0])
    assert (d["action"], d["mode"], d["event"]) == (1, "avoid", "avoid_takeover")
    # Blind (no Q): the path action; pointing north on an eastward path, turn right (action 3).
    assert nav.decide((0.0, 2.0), 0.0, None)["path_action"] == 3
    assert nav.counts() == (0, 1)
    with pytest.raises(ValueError, match="5 actions"):
        nav.decide((0.0, 2.0), 0.0, [1.0, 2.0])
    with pytest.raises(ValueError, match="not finite"):
        nav.decide((0.0, 2.0), 0.0, [1.0, 2.0, float("nan"), 0.0, 0.0])
    with pytest.raises(ValueError, match="at least two waypoints"):
        quadsim.Navigator((0.0, 1.0), [(0.0, 0.0)])


def test_missions_have_a_reachable_goal_with_unknown_obstacles_on_the_known_path(quadsim_required):
    import quadsim

    for seed in range(quadsim.MISSION_VALIDATION_SEED_START, quadsim.MISSION_VALIDATION_SEED_START + 3):
        m = quadsim.mission(seed)
        assert m is not None and m["family"] == quadsim.family_of_seed(seed)
        dist = math.dist(m["start_ned_m"], m["goal_ned_m"])
        assert 25.0 <= dist <= 50.0 and m["unknown_on_path"] >= 1
        known, full, (north_max, east_min, m_per_px) = quadsim.mission_maps(m["scenario_json"])
        assert known.shape == full.shape == (quadsim.MAP_HEIGHT, quadsim.MAP_WIDTH)
        assert np.all(full >= known) and full.sum() > known.sum(), "the full map holds the known one and more"
        to_px = lambda p: ((north_max - p[0]) / m_per_px, (p[1] - east_min) / m_per_px)  # noqa: E731
        assert quadsim.astar(known, to_px(m["start_ned_m"]), to_px(m["goal_ned_m"])) is not None
        way, length = quadsim.astar_path_m(known, (north_max, east_min, m_per_px), tuple(m["start_ned_m"]), tuple(m["goal_ned_m"]))
        assert way[0] == pytest.approx(m["start_ned_m"], abs=1e-3) and way[-1] == pytest.approx(m["goal_ned_m"])
        assert length >= dist and length == pytest.approx(sum(math.dist(a, b) for a, b in zip(way, way[1:])), rel=1e-4)
        assert json.loads(m["scenario_json"])["goal_ned_m"] == pytest.approx(list(m["goal_ned_m"]))
        toml = quadsim.mission_toml(seed, "world.json")
        assert "start_ned_m" in toml and 'scenario = "world.json"' in toml


def test_eval_mission_entry_point_flies_every_system_and_writes_its_table(quadsim_required, tmp_path, capsys, monkeypatch):
    flightd = RELEASE_BIN / "flightd"
    if not flightd.exists():
        pytest.fail(f"{flightd} is missing: run `bash scripts/setup.sh` (cargo build --release) first", pytrace=False)
    import tempfile

    from train.eval_mission import main

    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    out = tmp_path / "out"
    rc = main(["--seed-start", "4000000", "--episodes", "1", "--max-decisions", "30", "--pngs", "1", "--out", str(out), "--json"])
    assert rc == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(last["systems"]) == {"fused", "planner", "avoid"}
    assert all(s["missions"] == 1 for s in last["systems"].values())
    assert [p.name for p in scratch.glob("eval-mission-*")] == [], "the run left its scratch files behind"
    res = json.loads((out / "results.json").read_text())
    mission = res["missions"][0]
    for rec in mission["systems"].values():
        assert rec["decisions"] >= 1 and len(rec["track"]) == rec["decisions"] + 1
        assert rec["goal_reached"] + rec["collision"] + rec["timeout"] == 1
    assert (out / "table.md").read_text().startswith("# Semi-known missions: 1 missions, seeds 4000000..4000000, in-process")
    assert (out / f"mission_{mission['seed']}.png").stat().st_size > 0
    assert not (out / "missions.partial.jsonl").exists()
    assert res["git"]["commit"] and res["harness"] == "in-process"
