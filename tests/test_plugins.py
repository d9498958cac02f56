"""The planner plugin interface: importable without the env or torch, a registry that
third-party packages extend through an entry-point group, methods as named presets."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from scenesense_explore.cli import build_parser
from scenesense_explore.planners import (
    ENTRY_POINT_GROUP,
    METHODS,
    PLANNERS,
    FrontierExplorer,
    Plan,
    Planner,
    make_method,
    make_planner,
    method_names,
    planner_names,
    register_planner,
    resolve_method,
)


def test_planners_import_neither_the_env_nor_torch_nor_mujoco():
    code = (
        "import sys, scenesense_explore.planners\n"
        "bad = [m for m in ('torch', 'mujoco', 'scenesense_explore.env',"
        " 'scenesense_explore.predictor', 'scenesense_explore.runners') if m in sys.modules]\n"
        "print(bad)\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=120)


def test_methods_are_presets_of_a_plugin():
    assert {"conservative", "optimistic"} <= set(method_names())
    plugin, settings = resolve_method("optimistic", settings={"ompl": {"iterations": 10}})
    assert plugin == "frontier" and settings == {"policy": "optimistic", "ompl": {"iterations": 10}}
    planner = make_method("conservative", settings={"ompl": {"planner": "RRTstar"}})
    assert isinstance(planner, FrontierExplorer) and isinstance(planner, Planner)
    assert planner.config.policy == "conservative" and planner.config.ompl.planner == "RRTstar"
    assert METHODS["conservative"].settings == {"policy": "conservative"}, "presets unchanged"
    with pytest.raises(ValueError, match="unknown method"):
        make_method("teleport")
    with pytest.raises(ValueError, match="unknown planner plugin"):
        make_planner("teleport")


class Idle:
    def plan(self, occ_map, pose, prior=None):
        return Plan("no_path")

    def still_valid(self, occ_map, pose, plan):
        return True


def test_registered_plugins_are_built_and_checked():
    register_planner("idle-test", Idle)
    assert "idle-test" in planner_names()
    assert isinstance(make_planner("idle-test"), Idle)
    register_planner("not-a-planner-test", lambda: object())
    with pytest.raises(TypeError, match="lacks"):
        make_planner("not-a-planner-test")
    with pytest.raises(TypeError):
        register_planner("broken", 3)


@pytest.mark.slow
def test_third_party_plugins_are_found_through_the_entry_point_group(tmp_path):
    (tmp_path / "thirdparty_planner.py").write_text(
        textwrap.dedent(
            """
            from scenesense_explore.planners import Plan

            class Hold:
                def __init__(self, patience=1):
                    self.patience = patience

                def plan(self, occ_map, pose, prior=None):
                    return Plan("no_path")

                def still_valid(self, occ_map, pose, plan):
                    return True
            """
        )
    )
    dist = tmp_path / "thirdparty_planner-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: thirdparty-planner\nVersion: 0.1\n"
    )
    (dist / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\nhold = thirdparty_planner:Hold\n"
    )
    code = (
        f"import sys; sys.path.insert(0, {str(tmp_path)!r})\n"
        "from scenesense_explore.planners import make_planner, planner_names\n"
        "from scenesense_explore.cli import build_parser\n"
        "assert 'hold' in planner_names(), planner_names()\n"
        "assert make_planner('hold', patience=3).patience == 3\n"
        "build_parser().parse_args(['explore', '--planner', 'hold', '--out', 'x'])\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=120)


def test_cli_choices_come_from_the_registries():
    parser = build_parser()
    explore = parser._subparsers._group_actions[0].choices["explore"]
    choices = {a.dest: a.choices for a in explore._actions if a.choices is not None}
    assert list(choices["ompl_planner"]) == sorted(PLANNERS)
    assert tuple(choices["method"]) == method_names()
    assert tuple(choices["planner"]) == planner_names()
    with pytest.raises(SystemExit):
        parser.parse_args(["explore", "--ompl-planner", "FMT", "--out", "x"])


def test_the_soft_weight_reaches_prediction_methods_and_is_refused_elsewhere():
    from scenesense_explore.cli import _episode_config
    from scenesense_explore.planners import make_method

    args = ["explore", "--out", "x", "--soft-weight", "0"]
    cfg = _episode_config(build_parser().parse_args([*args, "--method", "scenesense-vote"]))
    assert cfg.planner_settings == {"soft_weight": 0.0}
    cfg = _episode_config(build_parser().parse_args([*args, "--method", "optimistic"]))
    with pytest.raises(ValueError, match=r"unknown FrontierExplorer settings.*soft_weight"):
        make_method(cfg.method, cfg.planner, cfg.planner_settings)


def test_plans_are_checked_when_made():
    with pytest.raises(ValueError, match="status"):
        Plan("teleported")
    with pytest.raises(ValueError, match=r"\(N, 2\) path"):
        Plan("ok")
    plan = Plan("ok", np.array([[0.0, 0.0], [1.0, 2.0]]))
    np.testing.assert_array_equal(plan.goal, [1.0, 2.0])
    assert plan.followable and not Plan("no_path").followable


def test_importing_the_package_changes_no_global_state():
    code = (
        "import warnings, logging\n"
        "from ompl import util as ou\n"
        "import numpy, scipy.special, scipy.ndimage, gymnasium, numba, fcl, mujoco, open3d\n"
        "import trimesh, tqdm  # third-party libraries set their own filters\n"
        "before = (list(warnings.filters), ou.getLogLevel(), logging.root.level,"
        " list(logging.root.handlers))\n"
        "import scenesense_explore, scenesense_explore.planners, scenesense_explore.runners\n"
        "after = (list(warnings.filters), ou.getLogLevel(), logging.root.level,"
        " list(logging.root.handlers))\n"
        "assert before == after, (before, after)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=120)


def test_cli_presets_are_the_predictors():
    from scenesense_explore.cli import CLI_CALIBRATIONS, CLI_PRECISIONS, CLI_PRESETS
    from scenesense_explore.predictor.calibration import CALIBRATIONS
    from scenesense_explore.predictor.config import PRECISIONS, PRESETS

    assert CLI_PRESETS == PRESETS
    assert CLI_PRECISIONS == PRECISIONS
    assert CLI_CALIBRATIONS == CALIBRATIONS
