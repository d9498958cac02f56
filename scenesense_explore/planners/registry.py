"""Planner plugins and methods.

A *plugin* is a factory that builds a ``Planner`` from keyword settings; plugins register
here or, from a third-party package, through the entry-point group ``ENTRY_POINT_GROUP``::

    [project.entry-points."scenesense_explore.planners"]
    my_planner = "my_package.module:MyPlanner"

A *method* is a named preset: a plugin plus its settings, and where its predicted layer comes
from. Sweeps, the CLI and reports name methods: ``conservative`` and ``optimistic`` are the
frontier explorer with either collision policy; ``scenesense`` (K = 1) and ``scenesense-vote``
(the checkpoint's K) the prediction-aware explorer fed the diffusion predictor, and ``oracle`` and
``heuristic`` the same explorer fed the ground truth or a trivial rule (the controls);
``clairvoyant`` the coverage route planned with the whole ground truth known (the reference).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any

from scenesense_explore.planners.clairvoyant import ClairvoyantPlanner, clairvoyant_robot_settings
from scenesense_explore.planners.explorer import FrontierExplorer, explorer_robot_settings
from scenesense_explore.planners.interface import Planner
from scenesense_explore.planners.predictive import PredictiveExplorer
from scenesense_explore.robots import RobotSpec

ENTRY_POINT_GROUP = "scenesense_explore.planners"

_PLUGINS: dict[str, Callable[..., Planner]] = {
    "frontier": FrontierExplorer.from_settings,
    "predictive": PredictiveExplorer.from_settings,
    "clairvoyant": ClairvoyantPlanner.from_settings,
}
# plugin -> the settings that fit it to a robot platform (its body for the safety margins)
_ROBOT_SETTINGS: dict[str, Callable[[RobotSpec], dict[str, Any]]] = {
    "frontier": explorer_robot_settings,
    "predictive": explorer_robot_settings,
    "clairvoyant": clairvoyant_robot_settings,
}


@dataclass(frozen=True)
class Method:
    """A named preset: which plugin, with which settings, and what fills its predicted layer
    (``prediction``: ``PredictionConfig`` fields of ``scenesense_explore.runners``; None: the
    planner gets no layer)."""

    planner: str
    settings: Mapping[str, Any] = field(default_factory=dict)
    description: str = ""
    prediction: Mapping[str, Any] | None = None
    # what the method trusts for stopping, where stricter than what it plans through
    # (``trusted.TRUSTS``; None: what it plans through, so no speed cap beyond the follower's)
    stop_trust: str | None = None


METHODS: dict[str, Method] = {
    "conservative": Method(
        "frontier", {"policy": "conservative"}, "frontier explorer; unobserved columns block"
    ),
    "optimistic": Method(
        "frontier", {"policy": "optimistic"}, "frontier explorer; unknown space is free"
    ),
    "safe-optimistic": Method(
        "frontier",
        {"policy": "optimistic"},
        "frontier explorer through unknown space that keeps a stop inside observed free space",
        stop_trust="observed",
    ),
    "scenesense": Method(
        "predictive",
        {"policy": "conservative"},
        "prediction-aware explorer; one diffusion sample per window (plain SceneSense)",
        {"source": "scenesense", "k": 1},
    ),
    "scenesense-vote": Method(
        "predictive",
        {"policy": "conservative"},
        "prediction-aware explorer; K diffusion samples per window (the checkpoint's), voted",
        {"source": "scenesense"},
    ),
    "oracle": Method(
        "predictive",
        {"policy": "conservative"},
        "control: the ground truth as the prediction (same windows and cadence)",
        {"source": "oracle"},
    ),
    "oracle-map": Method(
        "predictive",
        {"policy": "conservative"},
        "control: the whole house's ground truth as the prediction, from the start",
        {"source": "oracle-map"},
    ),
    "heuristic": Method(
        "predictive",
        {"policy": "conservative"},
        "control: a rule as the prediction (floor and walls continue)",
        {"source": "heuristic"},
    ),
    "clairvoyant": Method(
        "clairvoyant",
        {},
        "reference: a tour of views planned with the whole ground truth known",
        {"source": "oracle-map"},
    ),
}


def register_planner(
    name: str,
    factory: Callable[..., Planner],
    robot_settings: Callable[[RobotSpec], dict[str, Any]] | None = None,
) -> None:
    """Make ``factory(**settings)`` available as plugin ``name``; ``robot_settings(spec)``,
    if given, returns the settings that fit the plugin to a robot platform."""
    if not callable(factory):
        raise TypeError(f"planner factory for {name!r} must be callable")
    _PLUGINS[name] = factory
    if robot_settings is not None:
        _ROBOT_SETTINGS[name] = robot_settings


def register_method(name: str, method: Method) -> None:
    """Add a named preset (its plugin must exist when the method is built)."""
    METHODS[name] = method


def _entry_point_plugins() -> dict[str, Any]:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def planner_names() -> tuple[str, ...]:
    """Every plugin name: registered here and advertised by installed packages."""
    return tuple(sorted(set(_PLUGINS) | set(_entry_point_plugins())))


def method_names() -> tuple[str, ...]:
    return tuple(METHODS)


def _factory(name: str) -> Callable[..., Planner]:
    if name not in _PLUGINS:
        advertised = _entry_point_plugins()
        if name not in advertised:
            raise ValueError(f"unknown planner plugin {name!r}; choose from {planner_names()}")
        _PLUGINS[name] = advertised[name].load()
    return _PLUGINS[name]


def make_planner(name: str, **settings: Any) -> Planner:
    """Build plugin ``name`` with ``settings``; checks that it meets the ``Planner``
    interface."""
    planner = _factory(name)(**settings)
    if not isinstance(planner, Planner):
        raise TypeError(
            f"planner plugin {name!r} built a {type(planner).__name__}, which lacks "
            "plan(occ_map, pose, prior=None) and still_valid(occ_map, pose, plan)"
        )
    return planner


def resolve_method(
    name: str, planner: str | None = None, settings: Mapping[str, Any] | None = None
) -> tuple[str, dict[str, Any]]:
    """(plugin, settings) of method ``name``, with the plugin and settings overridden."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose from {method_names()}")
    method = METHODS[name]
    merged = _merge(dict(method.settings), dict(settings or {}))
    return planner or method.planner, merged


def make_method(
    name: str,
    planner: str | None = None,
    settings: Mapping[str, Any] | None = None,
    robot: RobotSpec | None = None,
) -> Planner:
    """Build method ``name`` (optionally with another plugin or extra settings), fitted to
    ``robot`` where the plugin takes a robot (given settings still win)."""
    plugin, merged = resolve_method(name, planner, settings)
    if robot is not None and plugin in _ROBOT_SETTINGS:
        merged = {**_ROBOT_SETTINGS[plugin](robot), **merged}
    return make_planner(plugin, **merged)


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """Settings merged key by key, nested mappings (such as ``ompl``) included."""
    for key, value in extra.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), Mapping):
            base[key] = _merge(dict(base[key]), dict(value))
        else:
            base[key] = value
    return base
