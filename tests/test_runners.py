"""The exploration loop: episodes, latency, replanning while moving, the CLI's episodes."""

import json
import subprocess
import sys

import numpy as np
import pytest

from scenesense_explore.houses import Box, boxes_to_mesh, export_mesh
from scenesense_explore.metrics import EpisodeRecorder
from scenesense_explore.planners import Candidate, Plan
from scenesense_explore.runners import (
    LOOPS,
    EpisodeConfig,
    EpisodeRunner,
    LatencyModel,
    LoopConfig,
    Mode,
    run_episode,
)


def test_metrics_of_a_scripted_trajectory_are_exact():
    rec = EpisodeRecorder(max_speed=1.0)
    speeds = [0.0, 0.5, 0.5, 0.05, 0.0, 0.5, 0.5, 0.5, 0.0, 0.0]
    waiting = [False, False, False, True, True, False, False, False, True, True]
    coverage = [0.1, 0.3, 0.5, 0.5, 0.5, 0.7, 0.85, 0.9, 0.9, 0.9]
    for i in range(10):
        info = {
            "sim_time_s": 0.1 * i,
            "coverage": coverage[i],
            "floor_area_m2": 10 * coverage[i],
            "pose": (0.05 * i, 0.0, 0.0),
            "collisions": i // 5,
            "collision_time_s": 0.02 * i,
        }
        rec.step(info, speeds[i], waiting[i])
    rec.plan(0.0, 0.010, 0.010, "ok", "start")
    rec.plan(0.3, 0.030, 0.030, "no_path", "path_invalid")
    rec.plan(0.5, 0.020, 0.020, "ok", "period", adopted=False)  # computed, not switched to
    m = rec.summary()
    assert m["time_to_50_s"] == pytest.approx(0.2) and m["time_to_80_s"] == pytest.approx(0.6)
    assert m["time_to_90_s"] == pytest.approx(0.7)
    assert m["distance_to_90_m"] == pytest.approx(0.35)
    assert m["path_length_m"] == pytest.approx(0.45)
    assert m["pauses"] == 2 and m["pause_time_s"] == pytest.approx(0.4)
    assert m["longest_pause_s"] == pytest.approx(0.2)
    assert m["stop_and_go"] == 2
    assert m["collisions"] == 1 and m["collision_time_s"] == pytest.approx(0.18)
    assert m["plans"] == 3 and m["plans_adopted"] == 1
    assert m["replans"] == 0 and m["replan_reasons"] == {}
    assert m["plan_failures"] == 1 and m["planning_ms_median"] == pytest.approx(20.0)


def test_latency_models():
    assert LatencyModel("zero").charge(0.3) == 0.0
    assert LatencyModel("measured").charge(0.3) == 0.3
    assert LatencyModel("fixed", 0.5).charge(0.3) == 0.5
    with pytest.raises(ValueError):
        LatencyModel("random")


@pytest.fixture(scope="module")
def closed_room(tmp_path_factory):
    """A 4 x 4 m closed room (floor, ceiling, four walls) as a mesh file."""
    room = [
        Box((-2, -2, -0.1), (2, 2, 0.0)),
        Box((-2, -2, 2.5), (2, 2, 2.6)),
        Box((-2, -2, 0), (-1.8, 2, 2.5)),
        Box((1.8, -2, 0), (2, 2, 2.5)),
        Box((-1.8, -2, 0), (1.8, -1.8, 2.5)),
        Box((-1.8, 1.8, 0), (1.8, 2, 2.5)),
    ]
    return str(export_mesh(boxes_to_mesh(room), tmp_path_factory.mktemp("room") / "room.ply"))


@pytest.mark.parametrize("loop", LOOPS)
def test_episode_ends_with_a_reason_in_a_closed_room(closed_room, loop):
    cfg = EpisodeConfig(
        latency=LatencyModel("zero"),
        loop=LoopConfig(kind=loop),
        time_limit_s=60,
        coverage_target=1.0,
    )
    result = run_episode(closed_room, cfg)
    m = result.metrics
    assert result.end_reason == "frontiers exhausted"
    assert m["coverage_final"] > 0.9 and m["collisions"] == 0 and m["loop"] == loop
    assert m["min_clearance_m"] > 0.0 and m["stops"] >= 0


@pytest.mark.parametrize("loop", LOOPS)
def test_the_runner_holds_one_mode_and_sets_every_attribute_in_init(closed_room, loop):
    cfg = EpisodeConfig(
        latency=LatencyModel("fixed", 0.2), loop=LoopConfig(kind=loop), time_limit_s=6.0
    )
    runner = EpisodeRunner(closed_room, cfg, ScriptedPlanner(lambda call: (A, 1.0, [])))
    attributes = set(vars(runner))
    assert runner.mode is Mode.PLANNING and runner.current is None and runner.follower is None
    seen = []
    original = runner.transition

    def spy(mode, **data):
        original(mode, **data)
        seen.append(mode)
        state = runner.state
        moving = mode in (Mode.FOLLOWING, Mode.ESCAPING)
        assert (state.follower is not None) == moving, "a follower exactly while moving"
        assert (state.plan is not None) == (moving or mode is Mode.LOOKING)
        assert (state.end_reason is not None) == (mode is Mode.DONE)
        assert state.arrival is None or mode is Mode.FOLLOWING

    runner.transition = spy
    result = runner.run()
    assert set(vars(runner)) - {"transition"} == attributes, "attributes made outside __init__"
    assert {Mode.WAITING, Mode.FOLLOWING, Mode.DONE} <= set(seen)
    assert seen[-1] is Mode.DONE and result.end_reason == runner.state.end_reason
    with pytest.raises(RuntimeError, match="no transition from done"):
        original(Mode.FOLLOWING)


class ScriptedPlanner:
    """Plans straight lines to scripted goals: ``script(call) -> (goal, utility, candidates)``."""

    def __init__(self, script):
        self.script = script
        self.calls = 0

    def plan(self, occ_map, pose, prior=None):
        goal, utility, candidates = self.script(self.calls)
        self.calls += 1
        goal = np.asarray(goal, float)
        path = np.stack([np.asarray(pose[:2], float), goal])
        return Plan("ok", path, utility=utility, candidates=candidates)

    def still_valid(self, occ_map, pose, plan):
        return True


def scripted_episode(room, script, margin=0.2, time_limit_s=2.6):
    cfg = EpisodeConfig(
        latency=LatencyModel("zero"),
        loop=LoopConfig(
            kind="receding_horizon", replan_period_s=0.5, switch_margin=margin, initial_spin=False
        ),
        time_limit_s=time_limit_s,
    )
    planner = ScriptedPlanner(script)
    result = run_episode(room, cfg, planner=planner)
    return result, planner


A, B = (1.2, 1.2), (-1.2, 1.2)


def test_a_plan_that_stays_valid_is_kept_through_replanning_cycles(closed_room):
    result, planner = scripted_episode(closed_room, lambda call: (A, 1.0, [Candidate(A, 1.0)]))
    plans = result.recorder.plans
    assert planner.calls >= 5, "the planner runs every cycle while the robot drives"
    assert sum(p["adopted"] for p in plans) == 1, "the first plan is kept: same goal"
    assert result.metrics["replans"] == 0
    assert result.metrics["pauses"] == 0


@pytest.mark.parametrize(("worth", "switched"), [(1.1, False), (1.5, True)])
def test_a_new_goal_must_be_clearly_better_to_switch(closed_room, worth, switched):
    def script(call):
        if call == 0:
            return A, 1.0, [Candidate(A, 1.0)]
        return B, worth, [Candidate(B, worth), Candidate(A, 1.0)]

    result, _ = scripted_episode(closed_room, script, margin=0.2)
    adopted = [p for p in result.recorder.plans if p["adopted"]]
    assert (len(adopted) > 1) == switched


def test_a_goal_no_longer_wanted_is_dropped(closed_room):
    def script(call):
        if call == 0:
            return A, 1.0, [Candidate(A, 1.0)]
        return B, 0.5, [Candidate(B, 0.5)]  # A is no longer among the goals

    result, _ = scripted_episode(closed_room, script)
    adopted = [p for p in result.recorder.plans if p["adopted"]]
    assert len(adopted) == 2 and adopted[1]["reason"] == "period"


def test_planning_latency_delays_the_plan_but_does_not_freeze_the_robot(closed_room):
    cfg = EpisodeConfig(
        latency=LatencyModel("fixed", 0.3),
        loop=LoopConfig(kind="receding_horizon", replan_period_s=0.5, initial_spin=False),
        time_limit_s=2.5,  # the robot has not reached A yet
    )
    planner = ScriptedPlanner(lambda call: (A, 1.0, [Candidate(A, 1.0)]))
    result = run_episode(closed_room, cfg, planner=planner)
    m = result.metrics
    # only the very first plan is waited for (0.3 s); later ones arrive while driving
    assert m["pauses"] == 1 and m["pause_time_s"] == pytest.approx(0.3)
    assert planner.calls >= 5


def test_any_planner_object_drives_the_episode_and_bad_ones_are_refused(closed_room):
    with pytest.raises(TypeError, match="Planner interface"):
        run_episode(closed_room, EpisodeConfig(time_limit_s=1.0), planner=object())
    with pytest.raises(ValueError, match="unknown method"):
        EpisodeConfig(method="teleport")
    with pytest.raises(ValueError, match="loop must be one of"):
        LoopConfig(kind="sprint")
    with pytest.raises(ValueError, match="unknown FrontierExplorer settings"):
        run_episode(closed_room, EpisodeConfig(planner_settings={"speed": 3}))


def run_cli(tmp_path, names, latency, loop):
    """The same explore command in fresh interpreters side by side, one per name (OMPL takes
    its seed once per process); each run's metrics and folder."""
    runs = []
    for name in names:
        cmd = [sys.executable, "-m", "scenesense_explore.cli", "explore", "--house", "9"]
        cmd += ["--seed", "3", "--method", "optimistic", "--loop", loop, "--latency", latency]
        cmd += ["--latency-s", "0.05", "--time-limit", "20", "--out", str(tmp_path / name)]
        runs.append(subprocess.Popen([*cmd, "--quiet"], stderr=subprocess.PIPE))
    for run in runs:
        _, err = run.communicate(timeout=300)
        assert run.returncode == 0, err.decode()[-2000:]
    return [(json.loads((tmp_path / n / "metrics.json").read_text()), tmp_path / n) for n in names]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("latency", "loop"),
    # stop-and-plan under fixed latency, and both loops under each: tests/test_episode_golden.py
    [("fixed", "receding_horizon")],
)
def test_same_seed_gives_the_same_episode(tmp_path, latency, loop):
    (a, out), _ = run_cli(tmp_path, ("a", "b"), latency, loop)
    assert (tmp_path / "a" / "metrics.json").read_bytes() == (
        tmp_path / "b" / "metrics.json"
    ).read_bytes()
    assert (tmp_path / "a" / "trajectory.csv").read_bytes() == (
        tmp_path / "b" / "trajectory.csv"
    ).read_bytes()
    assert a["path_length_m"] > 1.0 and a["loop"] == loop and a["method"] == "optimistic"
    for key in (
        "coverage_final",
        "time_to_90_s",
        "stops",
        "stop_time_s",
        "longest_stop_s",
        "pauses",
        "pause_time_s",
        "collisions",
        "min_clearance_m",
        "margin_time_s",
        "path_length_m",
        "latency_model",
    ):
        assert key in a
    assert "planning_ms_median" in json.loads((out / "timing.json").read_text())
    for name in ("trajectory.csv", "coverage.png", "run.png"):
        assert (out / name).stat().st_size > 0


@pytest.mark.slow
@pytest.mark.parametrize("method", ["conservative", "optimistic"])
def test_baselines_explore_a_test_house(method):
    m = run_episode(9, EpisodeConfig(method=method, latency=LatencyModel("zero"))).metrics
    assert m["coverage_final"] >= 0.9 and m["time_to_90_s"] is not None
    if method == "conservative":
        assert m["collisions"] == 0


@pytest.mark.slow
def test_follower_stays_within_the_margin_on_the_reproduced_corner_case():
    """House 9, seed 0, conservative, fixed latency 0.05 s, old loop: pure pursuit used to cut
    a wardrobe corner by 0.155 m (margin 0.08 m) at 123.9 s. In a fresh process: OMPL takes
    its seed once per process, so after other tests the same config is another episode."""
    script = (
        "import json\n"
        "from scenesense_explore.runners import EpisodeConfig, LatencyModel, LoopConfig, "
        "run_episode\n"
        "cfg = EpisodeConfig(method='conservative', loop=LoopConfig(kind='stop_and_plan'), "
        "latency=LatencyModel('fixed', 0.05), time_limit_s=200.0)\n"
        "m = run_episode(9, cfg).metrics\n"
        "print(json.dumps({k: m[k] for k in ('collisions', 'max_path_deviation_m', "
        "'ompl_seeded')}))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], check=True, capture_output=True, text=True, timeout=600
    )
    m = json.loads(out.stdout.strip().splitlines()[-1])
    assert m["ompl_seeded"] and m["collisions"] == 0
    assert m["max_path_deviation_m"] <= 0.08


def test_path_helpers():
    from scenesense_explore.planners import PathFollower, polyline_length, polyline_prefix

    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    np.testing.assert_allclose(polyline_prefix(path, 0.4), [[0, 0], [0.4, 0]])
    np.testing.assert_allclose(polyline_prefix(path, 1.5), [[0, 0], [1, 0], [1, 0.5]])
    np.testing.assert_allclose(polyline_prefix(path, 9.0), path)
    follower = PathFollower(path)
    np.testing.assert_allclose(follower.rest(np.array([0.3, 0.05])), [[0.3, 0], *path[1:]])
    assert polyline_length(path) == pytest.approx(3.0)


class ToAThenB:
    """Goal A; planned from (near) A, goal B."""

    def plan(self, occ_map, pose, prior=None):
        goal = np.array(B if np.hypot(*(np.asarray(pose[:2]) - A)) < 0.5 else A, float)
        path = np.stack([np.asarray(pose[:2], float), goal])
        return Plan("ok", path, utility=1.0, candidates=[Candidate(goal, 1.0)])

    def still_valid(self, occ_map, pose, plan):
        return True


def test_the_next_plan_is_ready_on_arrival(closed_room):
    cfg = EpisodeConfig(
        latency=LatencyModel("fixed", 0.3),
        loop=LoopConfig(kind="receding_horizon", replan_period_s=0.5, initial_spin=False),
        time_limit_s=7.0,
    )
    result = run_episode(closed_room, cfg, planner=ToAThenB())
    plans, m = result.recorder.plans, result.metrics
    preplanned = [p for p in plans if p["reason"] == "preplan" and p["adopted"]]
    assert len(preplanned) == 1, "the plan made from A is used when the robot gets there"
    assert m["pauses"] == 1, "only the very first plan is waited for"
    end = result.trajectory()[-1, 1:3]
    a_to_b = np.hypot(*np.subtract(B, A))
    assert np.hypot(*(end - np.array(B))) < a_to_b - 0.5, "the robot went on towards B"


def test_turning_arc_and_suffix():
    from scenesense_explore.planners import heading_error, polyline_suffix, turning_arc

    pose = np.array([0.0, 0.0, 0.0])
    arc = turning_arc(pose, np.array([0.0, 1.0]), 0.25)
    centre = np.array([0.0, 0.25])  # a left turn
    np.testing.assert_allclose(np.hypot(*(arc[:-1] - centre).T), 0.25, atol=1e-9)
    assert np.allclose(arc[0], 0.0) and np.allclose(arc[-1], [0.0, 1.0])
    last = np.array([*arc[-2], np.arctan2(*(arc[-1] - arc[-2])[::-1])])
    assert abs(heading_error(last, arc[-1])) < 1e-9
    assert turning_arc(pose, np.array([0.0, 0.3]), 0.25) is None  # inside the circle
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    np.testing.assert_allclose(polyline_suffix(path, 1.5), [[1.0, 0.5], [1.0, 2.0]])
    np.testing.assert_allclose(polyline_suffix(path, 9.0), [[1.0, 2.0]])


def test_a_moving_robot_rolls_onto_a_path_behind_a_corner_instead_of_turning_in_place(closed_room):
    class Turn:
        """Drive east; from x >= 1 m, a path that goes north."""

        def plan(self, occ_map, pose, prior=None):
            xy = np.asarray(pose[:2], float)
            goal = xy + ([0.0, 1.2] if xy[0] >= 1.0 else [1.5, 0.0])
            return Plan("ok", np.stack([xy, goal]), utility=1.0 + (xy[0] >= 1.0) * 10)

        def still_valid(self, occ_map, pose, plan):
            return True

    speeds = {}
    for radii in ((), (0.25, 0.12)):
        cfg = EpisodeConfig(
            latency=LatencyModel("zero"),
            loop=LoopConfig(
                kind="receding_horizon", initial_spin=False, switch_margin=0.1, join_radii_m=radii
            ),
            time_limit_s=6.0,
        )
        result = run_episode(closed_room, cfg, planner=Turn())
        speeds[radii] = result.metrics["stop_time_s"]
    assert speeds[()] >= 0.3 and speeds[(0.25, 0.12)] == 0.0  # a stop, then none


class ShortPathsOnly(ScriptedPlanner):
    """Accepts only paths of at most three points: a lead-in and a turn in place, never the
    many-vertex arc of a rolling join."""

    def still_valid(self, occ_map, pose, plan):
        return len(plan.path) <= 3


def test_a_merely_better_goal_behind_a_moving_robot_is_not_worth_a_turn_round(closed_room):
    behind = (-1.2, -1.2)  # the robot drives from the centre towards A at (1.2, 1.2)

    def script(wanted):
        def plans(call):
            if call == 0:
                return A, 1.0, [Candidate(A, 1.0)]
            # much better, but reachable only by braking and turning round
            return behind, 10.0, [Candidate(behind, 10.0)] + wanted

        return plans

    cfg = EpisodeConfig(
        latency=LatencyModel("zero"),
        loop=LoopConfig(kind="receding_horizon", replan_period_s=0.5, initial_spin=False),
        time_limit_s=1.5,
    )
    kept = run_episode(closed_room, cfg, planner=ShortPathsOnly(script([Candidate(A, 1.0)])))
    assert sum(p["adopted"] for p in kept.recorder.plans) == 1, "A is still wanted: kept"
    left = run_episode(closed_room, cfg, planner=ShortPathsOnly(script([])))
    assert sum(p["adopted"] for p in left.recorder.plans) == 2, "A is no longer wanted: left"


def test_the_robot_plans_from_the_path_it_follows_not_from_inside_the_margin(closed_room):
    cfg = EpisodeConfig(latency=LatencyModel("zero"), loop=LoopConfig(kind="receding_horizon"))
    runner = EpisodeRunner(closed_room, cfg, ScriptedPlanner(lambda call: (A, 1.0, [])))
    pose = runner.env.robot.pose.copy()
    beside = pose[:2] + np.array([0.0, 0.05])  # a path 0.05 m beside the robot, along x
    runner.follow(Plan("ok", np.stack([beside - (1.0, 0.0), beside + (1.0, 0.0)])))
    np.testing.assert_allclose(runner.anchor_pose(), [*beside, pose[2]], atol=1e-9)
    # further off than the follower's margin: the robot plans from where it is
    runner.follow(Plan("ok", np.stack([beside + (-1.0, 0.1), beside + (1.0, 0.1)])))
    np.testing.assert_allclose(runner.anchor_pose(), pose)
    runner.drop("arrived")
    np.testing.assert_allclose(runner.anchor_pose(), pose)


def _house_29_corner(recheck_reach_m: float | None) -> dict:
    """The first 15 s of optimistic on house 29, seed 0, in the receding horizon (fixed 0.1 s
    planning), in a fresh process (OMPL takes its seed only there): its path through unknown
    space turns round a box corner that the camera sees at 13.7 s; the next cycle is due at
    14.2 s."""
    code = f"""
import json
from scenesense_explore.runners import EpisodeConfig, LatencyModel, LoopConfig, run_episode
config = EpisodeConfig(
    seed=0,
    method="optimistic",
    planner_settings={{"ompl": {{"planner": "BITstar", "iterations": 1000}}}},
    loop=LoopConfig(kind="receding_horizon", recheck_reach_m={recheck_reach_m!r}),
    latency=LatencyModel("fixed", 0.1),
    time_limit_s=15.0,
)
print(json.dumps(run_episode(29, config).metrics, default=str))
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(done.stdout.splitlines()[-1])


@pytest.mark.slow
def test_a_path_is_checked_again_as_soon_as_an_obstacle_is_seen_near_it():
    late = _house_29_corner(None)  # checked at the cycles only: the robot touches the box
    assert late["collisions"] >= 1 and late["obstacle_rechecks"] == 0
    at_once = _house_29_corner(0.1)
    assert at_once["collisions"] == 0 and at_once["min_clearance_m"] > 0.05
    assert at_once["blocked_on_sight"] >= 1
    with pytest.raises(ValueError, match="recheck_reach_m"):
        LoopConfig(recheck_reach_m=-0.1)
