"""The interface every suite implements, and its YAML config.

Observations are plain dicts of numpy arrays, the same for every simulator:
  rgb      (H, W, 3) uint8, upright
  depth    (H, W) float32, metric depth in metres along the optical axis; 0 = no return
  proprio  (P,) float32, robot proprioception
  state    (S,) float64, full simulator state vector (for scripted/RL experts, never for policies)
  point_cloud_<variant>  (P, 3) float32, world-frame points of a crop variant (suites with `point_cloud`)
"""

from __future__ import annotations

import abc
from collections.abc import Collection
from dataclasses import dataclass, field
from importlib import resources
from typing import Any, TypeVar

import numpy as np
import yaml

from harness.budgets import native_image_size
from harness.errors import HarnessError
from harness.schema import check_keys, from_mapping, load_yaml

OptionsT = TypeVar("OptionsT")


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera in the OpenCV convention (x right, y down, z forward), in pixel indices.

    A pixel (u, v) with depth z back-projects to camera point ((u - cx) z / fx, (v - cy) z / fy, z),
    and ``cam_to_world`` maps it to the world frame.
    """

    name: str
    height: int
    width: int
    intrinsics: np.ndarray  # (3, 3)
    cam_to_world: np.ndarray  # (4, 4)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "height": self.height,
            "width": self.width,
            "intrinsics": self.intrinsics.tolist(),
            "cam_to_world": self.cam_to_world.tolist(),
        }


# What `harness run` trains without --budget / --policies, unless a suite says otherwise: the
# methods of the paper's Table 1, in its order, and the blind control (DP on proprioception alone:
# what a policy achieves without seeing), at the laptop budget.
TABLE1_POLICIES = ("h3dp", "dp", "dp_depth", "dp3")
BLIND_CONTROL = "dp-blind"
DEFAULT_POLICIES = (*TABLE1_POLICIES, BLIND_CONTROL)
DEFAULT_BUDGET = "cpu"
SUCCESS_RULES = ("first", "final")
# Protocol facts that were code before they were suite keys, each with the record key that code
# looked them up by (top-k by simulator, the paper's benchmark by suite name).
RECORDED_SINCE = {"top_k": "simulator", "benchmark": "name"}


@dataclass(frozen=True)
class SuiteConfig:
    name: str
    simulator: str
    expert: str
    camera: str
    max_episode_steps: int  # the evaluation protocol's episode cap
    shadows: bool
    max_valid_depth_m: float
    depth_range_m: tuple[float, float]
    groups: dict[str, list[str]]
    paper_groups: list[str]
    cameras: dict[str, dict[str, Any]] = field(default_factory=dict)
    point_cloud: dict[str, Any] | None = None  # n_points and crop boxes per variant (harness.suites.pointcloud)
    # When an episode succeeds: "first" ends it at the first success step (Meta-World, robosuite);
    # "final" runs it to the cap and scores the last step (3D Diffusion Policy's Adroit protocol).
    success_rule: str = "first"
    # What a simulator is built with beyond the task (robosuite: robot, arm controller, control rate);
    # recorded with the suite config in every run record and in the dataset's attributes.
    simulator_options: dict[str, Any] = field(default_factory=dict)
    # What `harness run --suite <this>` trains when --budget / --policies are not given.
    default_budget: str = DEFAULT_BUDGET
    default_policies: list[str] = field(default_factory=lambda: list(DEFAULT_POLICIES))
    # The protocol's per-seed metric (Section 4.1.1): the mean of the k highest evaluation success
    # rates over training (5 on Meta-World and Adroit, the single highest elsewhere).
    top_k: int = 1
    # The paper's benchmark this suite reproduces, as its tables name it (results/paper/*.csv's
    # `benchmark` column); None for a suite outside the paper. `harness run --suite all` runs these.
    benchmark: str | None = None

    def depth_range_for(self, camera: str | None) -> tuple[float, float]:
        """The layering depth range of a camera: its own `depth_range_m` (a camera placed
        elsewhere sees the workspace at other depths), else the suite's."""
        spec = self.cameras.get(camera or self.camera, {})
        return tuple(float(x) for x in spec.get("depth_range_m", self.depth_range_m))

    @staticmethod
    def _read_yaml(text: str, source: str) -> dict[str, Any]:
        try:
            raw = load_yaml(text, source)
        except yaml.YAMLError as exc:
            raise HarnessError(f"{source}: invalid YAML ({exc.__class__.__name__})") from exc
        if not isinstance(raw, dict):
            raise HarnessError(f"{source}: expected a mapping at the top level")
        if "extends" in raw:  # a variant of a packaged suite: its keys override the base's
            base = raw.pop("extends")
            raw = {**SuiteConfig._read_yaml(SuiteConfig._packaged_text(base), f"suite config {base}.yaml"), **raw}
        return raw

    @staticmethod
    def _packaged_text(name: str) -> str:
        path = resources.files("harness") / "configs" / "suites" / f"{name}.yaml"
        if not path.is_file():
            raise HarnessError(f"no packaged suite config {name}.yaml")
        return path.read_text()

    @classmethod
    def from_yaml_text(cls, text: str, source: str) -> SuiteConfig:
        return cls.from_mapping(cls._read_yaml(text, source), source)

    @classmethod
    def from_mapping(cls, raw: dict[str, Any], source: str) -> SuiteConfig:
        """A config from its YAML (or its JSON form in a run record)."""
        check_keys(cls, raw, source)
        config = cls(**{**raw, "depth_range_m": tuple(float(x) for x in raw["depth_range_m"])})
        if config.success_rule not in SUCCESS_RULES:
            raise HarnessError(f"{source}: success_rule must be one of {', '.join(SUCCESS_RULES)}, "
                               f"got {config.success_rule!r}")
        if config.top_k < 1:
            raise HarnessError(f"{source}: top_k must be at least 1, got {config.top_k}")
        for group in config.paper_groups:
            if group not in config.groups:
                raise HarnessError(f"{source}: paper group {group!r} is not among the groups")
        return config

    @classmethod
    def from_record(cls, raw: dict[str, Any], source: str) -> SuiteConfig:
        """A config from its JSON form in a run record. A record written before a protocol fact was a
        suite key (RECORDED_SINCE) ran under the value code then looked up, which today's packaged
        suite of that name holds."""
        check_keys(cls, raw, source)
        facts = {}
        for key, by in RECORDED_SINCE.items():
            if key not in raw and (resources.files("harness") / "configs" / "suites" / f"{raw[by]}.yaml").is_file():
                facts[key] = getattr(cls.packaged(raw[by]), key)
        return cls.from_mapping({**raw, **facts}, source)

    @classmethod
    def packaged(cls, name: str) -> SuiteConfig:
        return cls.from_yaml_text(cls._packaged_text(name), f"suite config {name}.yaml")


@dataclass(frozen=True)
class NoSimulatorOptions:
    """The simulator options of a suite whose simulator takes none (Meta-World)."""


def read_simulator_options(config: SuiteConfig, options_type: type[OptionsT]) -> OptionsT:
    """A suite config's `simulator_options` as its simulator's typed options: a misspelled, missing or
    mistyped key is one HarnessError (a misspelling would otherwise leave a default in force unseen)."""
    return from_mapping(options_type, config.simulator_options, f"suite {config.name}: simulator_options")


class SuiteEnv(abc.ABC):
    """One task of one suite, rendering RGB-D from one camera."""

    task: str
    action_dim: int
    max_episode_steps: int
    success_rule: str = "first"  # the suite config's: see SuiteConfig.success_rule

    @abc.abstractmethod
    def reset(self, seed: int) -> dict[str, np.ndarray]:
        """Start an episode whose initial state (object and goal positions) is a function of seed."""

    @abc.abstractmethod
    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], bool, dict[str, Any]]:
        """Apply one action; returns (observation, success, info)."""

    @abc.abstractmethod
    def camera_model(self) -> CameraModel | None:
        """The rendering camera, or None when the env was made without rendering."""

    @property
    @abc.abstractmethod
    def observation_keys(self) -> tuple[str, ...]:
        """Keys of every observation this env returns."""

    def observe_only(self, keys: tuple[str, ...]) -> None:  # noqa: B027 - optional hook
        """From now on the caller reads only `keys` (a policy's obs_keys in evaluation): the env may
        skip computing the others (MuJoCo suites: point clouds for an image policy)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        pass


class RenderingSuiteEnv(SuiteEnv):
    """An env that may render frames (rgb, depth) and the point clouds of its suite's crops: the keys
    it observes follow from `renders` and `_point_clouds` (a PointCloudSpec, or None)."""

    _point_clouds = None

    @property
    @abc.abstractmethod
    def renders(self) -> bool:
        """Whether this env was made to render (observations with frames)."""

    @property
    def observation_keys(self) -> tuple[str, ...]:
        keys = ("proprio", "state")
        if self.renders:
            keys += ("rgb", "depth") + (self._point_clouds.keys() if self._point_clouds else ())
        return keys

    def renderer_info(self) -> dict[str, str] | None:
        """What draws its frames (OpenGL's vendor, renderer and version strings for MuJoCo), recorded
        with a demo store: pixels may differ between renderers; None when it does not render or
        cannot tell."""
        return None

    # False after `observe_only` with no image key: a MuJoCo env then skips rendering (a blind
    # policy's evaluation), until a call with one (an episode recorded for its video).
    _frames_wanted = True

    def observe_only(self, keys: tuple[str, ...]) -> None:
        # Farthest-point sampling of two clouds is ~2 ms of a ~30 ms step on a CPU.
        clouds = set(self._point_clouds.keys()) if self._point_clouds is not None else set()
        if clouds and not set(keys) & clouds:
            self._point_clouds = None
        # Rendering is ~18 ms of a ~29 ms Meta-World step at 84x84 under llvmpipe.
        self._frames_wanted = bool(set(keys) & ({"rgb", "depth"} | clouds))


class Suite(abc.ABC):
    """A set of tasks on one simulator, with groups as in the paper's tables."""

    config_name: str
    options_type: type = NoSimulatorOptions  # the dataclass its `simulator_options` must fit
    # make_env builds env_type(task, config, render=..., image_size=..., camera=...); its module
    # imports the simulator only when an env is built
    env_type: type[SuiteEnv]

    def __init__(self, config: SuiteConfig | None = None):
        if type(self).make_env is Suite.make_env and not hasattr(type(self), "env_type"):
            raise TypeError(f"{type(self).__name__} names no env_type (the SuiteEnv that make_env builds) "
                            "and does not override make_env")
        self.config = config or SuiteConfig.packaged(self.config_name)
        self.options = read_simulator_options(self.config, self.options_type)  # checked before any env is made

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def tasks(self) -> list[str]:
        ordered: dict[str, None] = {}
        for members in self.config.groups.values():
            ordered.update(dict.fromkeys(members))
        return list(ordered)

    @property
    def paper_tasks(self) -> list[str]:
        """The tasks of the paper's benchmark; for a suite outside the paper, all of its tasks."""
        if not self.config.paper_groups:
            return self.tasks
        return [t for g in self.config.paper_groups for t in self.config.groups[g]]

    def group_of(self, task: str) -> str:
        for group, members in self.config.groups.items():
            if task in members:
                return group
        raise HarnessError(f"unknown task {task!r} for suite {self.name!r}")

    def check_task(self, task: str) -> str:
        if task not in self.tasks:
            raise HarnessError(
                f"unknown task {task!r} for suite {self.name!r}; known: {', '.join(self.tasks)}")
        return task

    def resolve_tasks(self, spec: str) -> list[str]:
        """'all' (the paper's tasks), a group name, or a comma-separated list of tasks/groups."""
        if spec == "all":
            return self.paper_tasks
        resolved: dict[str, None] = {}
        for item in (s.strip() for s in spec.split(",") if s.strip()):
            members = self.config.groups.get(item, [item])
            resolved.update(dict.fromkeys(self.check_task(t) for t in members))
        if not resolved:
            raise HarnessError(f"no tasks in {spec!r}")
        return list(resolved)

    def episode_cap(self, task: str) -> int:
        """The protocol's episode cap of one task (the suite's, unless its tasks name their own)."""
        return self.config.max_episode_steps

    def task_object_position(self, task: str, state: np.ndarray) -> np.ndarray | None:
        """The task object's world position (m) in a state vector (an observation's `state`), for success
        by layout: how far an episode's object lies from the demonstrations'. None where the suite
        does not say."""
        return None

    def check_simulator_has(self, known: Collection[str], what: str) -> None:
        """Refuse, as the suite is built, a config naming a task the simulator has no environment for
        (`what`: "Adroit environment")."""
        unknown = sorted(set(self.tasks) - set(known))
        if unknown:
            raise HarnessError(f"suite {self.name}: no {what} for {', '.join(unknown)}; known: {', '.join(known)}")

    def make_env(self, task: str, *, render: bool = True, image_size: tuple[int, int] | None = None,
                 camera: str | None = None) -> SuiteEnv:
        """Build the env for one task, at the suite's native image size and camera unless told."""
        self.check_task(task)
        return self.env_type(task, self.config, render=render,
                             image_size=tuple(image_size or native_image_size(self.name)),
                             camera=camera or self.config.camera)

    def unavailable(self) -> str | None:
        """Why this suite cannot run here (its simulator or assets missing), or None."""
        return None

    def task_unavailable(self, task: str) -> str | None:
        """Why one task of this suite cannot run here (its assets missing, or a task the paper ran on
        a simulator this suite does not have), or None. Such tasks stay listed, so tables and
        `harness run` can say why they are empty."""
        return None

    @abc.abstractmethod
    def versions(self) -> dict[str, str]:
        """Simulator package versions, recorded in every dataset and result."""
