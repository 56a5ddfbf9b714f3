"""avoid_everything: MπFormer, MπNets and ROPE (Fishman et al., CoRL 2024)
from Python, on numpy arrays.

The engine is the Rust library of this repository (the ``avoid`` binary's):
the policy runs on a GPU through wgpu, on Mesa's software Vulkan driver, or
natively on the CPU (``adapter="cpu"``, no driver needed). Every call
releases the GIL while it works.

    >>> import avoid_everything as ae
    >>> policy = ae.Policy()                      # the shipped default model
    >>> problem = ae.generate("cubby", seed=1)[0]
    >>> points = problem.scene.surface_points(policy.obstacle_points)
    >>> step = policy.step(points, problem.start, problem.target)
    >>> step.next_q                                # radians, [7]

Units are metres and radians; poses are 4 × 4 world ← frame matrices
(numpy's row-major layout); quaternions are w, x, y, z.
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, List, NamedTuple, Optional, Sequence, Tuple, Union

import numpy as np

from . import _native
from ._arrays import array as _array
from ._arrays import is_torch as _is_torch
from ._errors import (
    AvoidError,
    AvoidFileNotFoundError,
    AvoidOSError,
    DeviceError,
    InvalidInputError,
    InvalidTypeError,
)

__version__: str = _native.__version__

Scene = _native.Scene
Problem = _native.Problem
Robot = _native.Robot

__all__ = [
    "AvoidError",
    "AvoidFileNotFoundError",
    "AvoidOSError",
    "DeviceError",
    "InvalidInputError",
    "InvalidTypeError",
    "Policy",
    "Problem",
    "Robot",
    "Scene",
    "Step",
    "collision_check",
    "dagger",
    "device_info",
    "evaluate",
    "generate",
    "load_problems",
    "plan",
    "rollout",
    "rope",
    "save_problems",
    "train",
]

PathLike = Union[str, "os.PathLike[str]"]


class Step(NamedTuple):
    """One policy step: ``next_q`` (the configuration to command, radians),
    ``delta`` (``next_q - q``) and ``delta_normalized`` (the network's raw
    output, in the [-1, 1] joint space)."""

    next_q: np.ndarray
    delta: np.ndarray
    delta_normalized: np.ndarray


class Policy:
    """A trained MπFormer or MπNets on a compute device.

    ``weights``: a safetensors file of ours or a converted official
    checkpoint (``tools/convert_checkpoint.py``), its bytes, or ``None`` for
    the shipped default model. ``adapter``: ``"auto"`` (a hardware GPU if
    there is one, else the CPU), ``"gpu"``, ``"software"`` (lavapipe) or
    ``"cpu"``; ``None`` reads ``AVOID_ADAPTER``. ``model``: ``"mpiformer"``
    or ``"mpinets"`` to insist on one (the file's tensors say which it is; a
    mismatch is an error). ``heads``: the attention heads of an official
    state dict (which carries no config).
    """

    def __init__(
        self,
        weights: Union[PathLike, bytes, None] = None,
        adapter: Optional[str] = None,
        model: Optional[str] = None,
        heads: Optional[int] = None,
    ) -> None:
        if model not in (None, "mpiformer", "mpinets"):
            raise InvalidInputError(f"model {model!r}: expected 'mpiformer', 'mpinets' or None")
        if weights is not None and not isinstance(weights, (bytes, bytearray)):
            weights = os.fspath(weights)
        elif isinstance(weights, bytearray):
            weights = bytes(weights)
        self._native = _native.Policy(weights, adapter, heads)
        if model is not None and model != self._native.model:
            raise InvalidInputError(
                f"the weights ({self._native.source}) hold a {self._native.model} model, not {model}"
            )

    @property
    def model(self) -> str:
        """``"mpiformer"`` or ``"mpinets"``."""
        return self._native.model

    @property
    def obstacle_points(self) -> int:
        """How many obstacle points each observation holds."""
        return self._native.obstacle_points

    @property
    def robot_points(self) -> int:
        return self._native.robot_points

    @property
    def config(self) -> Dict[str, Any]:
        """The model's configuration (width, layers, point counts …)."""
        return json.loads(self._native.config_json)

    @property
    def adapter(self) -> str:
        """The device it runs on."""
        return self._native.adapter

    @property
    def source(self) -> str:
        """Where the weights came from."""
        return self._native.source

    def step(self, obstacle_points: Any, q: Any, target: Any) -> Step:
        """One policy step.

        ``obstacle_points`` [N, 3] (N = ``self.obstacle_points``), ``q`` [7]
        (radians) and ``target`` [4, 4] (world ← right_gripper), or the same
        with a leading batch axis B for B observations at once. Returns a
        :class:`Step` whose arrays are [7] (or [B, 7]).
        """
        q = _array(q, "q", np.float64)
        single = q.ndim == 1
        pts = _array(obstacle_points, "obstacle_points", np.float32)
        target = _array(target, "target", np.float64)
        if single:
            q, pts, target = q[None], pts[None], target[None]
        next_q, delta, normalized = self._native.step(pts, q, target)
        if single:
            return Step(next_q[0], delta[0], normalized[0])
        return Step(next_q, delta, normalized)

    def step_depth(
        self,
        depth: Any,
        camera: Any,
        q: Any,
        target: Any,
        intrinsics: Optional[Dict[str, float]] = None,
        seed: int = 0,
    ) -> Step:
        """One step from a depth frame: ``depth`` [H, W] metres (0 = no
        return) taken at configuration ``q`` by a camera at ``camera`` [4, 4]
        (world ← camera, OpenCV axes: x right, y down, z forward).
        ``intrinsics``: width, height, fx, fy, cx, cy (default: the MπNets
        640 × 480 camera). The robot is cut out of the cloud and the rest
        cropped to the workspace and downsampled to the model's count."""
        depth = _array(depth, "depth", np.float32)
        camera = _array(camera, "camera", np.float64)
        q = _array(q, "q", np.float64)
        target = _array(target, "target", np.float64)
        next_q, delta, normalized = self._native.step_depth(
            depth, camera, q, target, json.dumps(intrinsics) if intrinsics else None, seed
        )
        return Step(next_q, delta, normalized)

    def forward(self, *args: Any, fps_seed: Optional[int] = None) -> Any:
        """The official model's ``forward`` on its own arguments, so code
        written against the released PyTorch models can call this one.

        MπFormer: ``forward(point_cloud [B, N, 3], point_cloud_labels
        [B, N, 1], q [B, 7], bounds [2, 3])``; MπNets: ``forward(xyz [B, N,
        4], q [B, 7])``; q normalised to [-1, 1]. Returns ``delta_q`` [B, 7]
        (normalised), a torch tensor when the inputs were torch tensors.
        ``fps_seed`` starts furthest point sampling at seeded random indices
        (the official ``random_start=True``) instead of index 0.
        """
        names = (
            ["point_cloud", "point_cloud_labels", "q", "bounds"]
            if self.model == "mpiformer"
            else ["xyz", "q"]
        )
        if len(args) != len(names):
            raise InvalidInputError(
                f"{self.model} forward takes {len(names)} arguments ({', '.join(names)}); got {len(args)}"
            )
        torch_device = next((a.device for a in args if _is_torch(a)), None)
        inputs = [(n, _array(a, n, np.float32)) for n, a in zip(names, args)]
        delta = self._native.forward(inputs, fps_seed)
        if torch_device is not None:
            import torch

            return torch.from_numpy(delta).to(torch_device)
        return delta

    __call__ = forward

    def __repr__(self) -> str:
        return repr(self._native)


def _problems(problems: Union[PathLike, Sequence[Problem]]) -> Tuple[List[Problem], str]:
    """The problems, and where they came from (as a report names it)."""
    if isinstance(problems, (str, os.PathLike)):
        return load_problems(problems), os.fspath(problems)
    problems = list(problems)
    for i, p in enumerate(problems):
        if not isinstance(p, Problem):
            raise InvalidTypeError(f"problems[{i}] is a {type(p).__name__}, not a Problem")
    return problems, f"{len(problems)} problems from Python"


def _policy(policy: Union[Policy, PathLike, bytes, None], adapter: Optional[str]) -> Policy:
    return policy if isinstance(policy, Policy) else Policy(policy, adapter=adapter)


def device_info(adapter: Optional[str] = None) -> Dict[str, Any]:
    """The device an adapter choice opens: name, backend, whether it is the host CPU."""
    return _native.device_info(adapter)


def collision_check(
    q: Any, scene: Scene, rule: str = "evaluation", adapter: Optional[str] = None
) -> Dict[str, np.ndarray]:
    """Scene and self collisions of configurations ``q`` [B, 7] (or [7]) in
    ``scene``. ``rule="evaluation"``: a sphere touching an obstacle (sdf ≤ r)
    collides, as the evaluation judges; ``"planning"``: within 5 mm, as
    the expert plans. Returns ``scene_collision``, ``self_collision`` (bool)
    and ``scene_clearance``, ``self_clearance`` (metres), each [B] (0-d arrays for one q)."""
    return _native.collision_check(q, scene, rule, adapter)


def load_problems(path: PathLike) -> List[Problem]:
    """Problems from our problems.json or an official .hdf5 file."""
    return _native.load_problems(os.fspath(path))


def save_problems(problems: Sequence[Problem], path: PathLike) -> None:
    """Writes problems.json (atomically)."""
    _native.save_problems(list(problems), os.fspath(path))


def generate(env: str, seed: int = 0, count: int = 1, ik_retries: int = 1000) -> List[Problem]:
    """Problems 0..count of the ``"cubby"`` or ``"tabletop"`` set made with
    ``seed``: the same problems ``avoid scene`` writes."""
    return _native.generate(env, seed, count, ik_retries)


def plan(problem: Problem, planner: str = "rrt-connect", seed: int = 0) -> np.ndarray:
    """The expert's trajectory from ``problem.start`` to ``problem.goal``
    (``"rrt-connect"`` or ``"rrt-star"``, then corner cutting, shortcuts
    and smoothing, sampled at 0.055 s): [T, 7] radians."""
    return _native.plan(problem, planner, seed)


def rollout(
    policy: Union[Policy, PathLike, None],
    problems: Union[PathLike, Sequence[Problem]],
    steps: int = 70,
    batch: int = 16,
    observation: str = "full",
    observation_seed: int = 0,
    adapter: Optional[str] = None,
) -> Dict[str, Any]:
    """Rolls the policy out on every problem for ``steps`` steps, ``batch``
    at a time, as the evaluation does. ``observation``: ``"full"`` (points
    on the primitives) or ``"depth"`` (one randomised depth camera per
    problem). Returns ``trajectories`` (a [T, 7] array per problem, the
    start first), ``results`` (per problem: reached_at, collisions, errors)
    and ``summary`` (the metrics)."""
    problems, source = _problems(problems)
    return _native.rollout(
        _policy(policy, adapter)._native, problems, steps, batch, observation, observation_seed, source
    )


def evaluate(
    policy: Union[Policy, PathLike, None],
    problems: Union[PathLike, Sequence[Problem]],
    batch: int = 16,
    observation: str = "full",
    observation_seed: int = 0,
    adapter: Optional[str] = None,
) -> Dict[str, Any]:
    """The paper's evaluation (70 steps per problem): the report ``avoid
    eval`` writes as eval.json — ``summary`` (success_rate,
    reaching_success_rate, scene_collision_rate_of_reached, collision_rate,
    …, in per cent), ``problems`` (one row each) and ``info``."""
    problems, source = _problems(problems)
    return _native.evaluate(
        _policy(policy, adapter)._native, problems, batch, observation, observation_seed, source
    )


def train(
    config: Optional[PathLike] = None,
    *,
    resume: bool = False,
    adapter: Optional[str] = None,
    quiet: bool = False,
    **settings: Any,
) -> Dict[str, Any]:
    """``avoid train`` as a call. ``config``: a TOML recipe (for example
    ``assets/weights/default.toml``); ``settings``: any of its keys (data,
    out, steps, batch, d_model, layers, lr_max, …), overriding the file.
    Progress goes to stderr (``quiet=True`` silences it). Ctrl-C finishes
    the current step, writes a checkpoint, then raises KeyboardInterrupt;
    ``resume=True`` continues from it. Returns the run's summary."""
    for key in ("data", "out", "init", "val_problems"):
        if key in settings and settings[key] is not None:
            settings[key] = os.fspath(settings[key])
    return _native.train(
        json.dumps(settings),
        None if config is None else os.fspath(config),
        resume,
        adapter,
        quiet,
    )


def _flags(settings: Dict[str, Any]) -> List[str]:
    """Keyword arguments as the CLI's flags: ``max_iterations=5`` →
    ``--max-iterations 5``, ``conservative=True`` → ``--conservative``,
    ``False`` and ``None`` left out."""
    flags: List[str] = []
    for key, value in settings.items():
        if value is None or value is False:
            continue
        flags.append("--" + key.replace("_", "-"))
        if value is not True:
            flags.append(os.fspath(value) if isinstance(value, os.PathLike) else str(value))
    return flags


def rope(
    init: PathLike,
    data: PathLike,
    out: PathLike = "rope-out",
    *,
    adapter: Optional[str] = None,
    quiet: bool = False,
    **settings: Any,
) -> Dict[str, Any]:
    """ROPE fine-tuning, ``avoid rope`` as a call: roll the policy out from
    the expert states of ``data``, correct the states that collide, and
    train on the corrections. ``settings``: any of the CLI's flags in
    snake_case (``updates=1000``, ``batch=10``, ``ratio=0.2``,
    ``rollout_steps=50``, ``margin=0.001``, ``correction_optimizer="released"``,
    ``lr_max=7e-5``, ``val_problems=...``, ``resume=True`` …), with the CLI's
    defaults. Ctrl-C finishes the update, writes a checkpoint and raises
    KeyboardInterrupt. Returns the run's summary."""
    flags = _flags({"init": init, "data": data, "out": out, **settings})
    return _native.rope(flags, adapter, quiet)


def dagger(
    init: PathLike,
    data: PathLike,
    out: PathLike = "dagger-out",
    *,
    adapter: Optional[str] = None,
    quiet: bool = False,
    **settings: Any,
) -> Dict[str, Any]:
    """DAgger (``conservative=True``: conservative DAgger), ``avoid dagger``
    as a call: roll out, ask the expert planner at the states before each
    collision, aggregate, fine-tune. ``settings``: the CLI's flags in
    snake_case (``rounds=3``, ``problems_per_round=64``,
    ``steps_per_round=100``, ``planner="rrt-connect"`` …). Returns the
    run's summary (one row per round)."""
    flags = _flags({"init": init, "data": data, "out": out, **settings})
    return _native.dagger(flags, adapter, quiet)
