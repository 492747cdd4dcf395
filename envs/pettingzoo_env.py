"""PettingZoo environments of the drone swarm: a native ``ParallelEnv`` and its AEC form.

    from herdsim.envs.pettingzoo_env import parallel_env, env
    penv = parallel_env(backend="pointmass", n_drones=10, task="aggregate")
    obs, infos = penv.reset(seed=0)
    obs, rewards, terminations, truncations, infos = penv.step({a: penv.action_space(a).sample()
                                                                 for a in penv.agents})
    aec = env(n_drones=10)          # AEC: PettingZoo's parallel_to_aec converter, each action checked on its turn
"""

from __future__ import annotations

import functools
import itertools
import operator
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from herdsim.envs.benchmark.tasks import REWARD_TERMS, TERMINATION_CAUSES
from herdsim.envs.core import CoreBackedEnv, SingleWorldCore
from herdsim.envs.swarm_env import SwarmEnvConfig, check_seed

_DTYPE = operator.attrgetter("dtype")

VERSION = 0
"""Env version (the ``-v0`` of the Gymnasium ids); bump on any change to spaces, dynamics or rewards."""


class HerdParallelEnv(CoreBackedEnv, ParallelEnv):
    """Drone swarm (Sun, Gu & Lü 2024), every drone an agent acting simultaneously. Version 0.

    **Agents**: ``drone_0`` … ``drone_{n-1}``. A terminated drone gets its last observation, reward and
    ``terminations[agent] = True`` from the step that ends it, is then gone from ``agents`` and never
    returns; its drone leaves every neighbour graph and the negotiation, and is frozen (point mass: at
    rest) or falls with its motors cut (MuJoCo).

    **Action** (float32 Box per drone; values outside the box are clipped; ``action_type``):

    ============== ======== ============================================================================
    action_type    shape    meaning and bounds
    ============== ======== ============================================================================
    acceleration   (2,)     desired horizontal acceleration (ax, ay), m/s², each in ±max_acceleration
                            (default 4): the swarm law's output, integrated (point mass) or flown through
                            the acceleration → attitude/thrust converter, the attitude controller and the
                            altitude hold on the task's altitude reference (MuJoCo), as the scripted
                            controllers and ``herdsim fly`` are
    attitude       (4,)     MuJoCo only: roll, pitch in ±max_tilt (30°), yaw in ±π (rad, Z-Y-X) and the
                            collective thrust in [0, 4 · max rotor thrust] N
    rotor_thrust   (4,)     MuJoCo only: rotor thrusts in [0, max rotor thrust] N (rotors front-right,
                            front-left, rear-left, rear-right)
    ============== ======== ============================================================================

    **Observation** (float32 ``(41,)`` for m = 6 sectors, the same on both backends, swarm units; named
    slices in :class:`~herdsim.controllers.observation_layout.ObservationLayout`, e.g.
    ``layout.get(obs, "sector_rel_pos")``):

    ====================== ========= ====================================================================
    field                  slice     content
    ====================== ========= ====================================================================
    velocity               [0:3]     own velocity (vx, vy, vz), m/s (vz = 0 on the point mass)
    altitude_error         [3:4]     z − z_ref, m (0 on the point mass)
    centre_offset          [4:6]     p̂ − p: the negotiated virtual centre relative to the drone, m
    centre_velocity        [6:8]     v̂ − v, m/s
    centre_acceleration    [8:10]    â, the negotiated centre acceleration, m/s²
    sector_rel_pos         [10:22]   per sector k (bearing in [k·60°, (k+1)·60°) from +x): the nearest
                                     neighbour's p_j − p_i, m (0 if none)
    sector_rel_vel         [22:34]   its v_j − v_i, m/s
    sector_present         [34:40]   1 where the sector holds a neighbour
    herding                [40:41]   the role flag ς (1: a boundary drone, fewer than m sectors occupied)
    ====================== ========= ====================================================================

    The env runs the negotiation protocol (:class:`~herdsim.controllers.negotiation.Negotiator`) as each
    drone's communication layer over the metric graph within ``sensing_range``. Non-flag entries are
    clipped to ±1e6. ``state()`` (``state_space``) is a global state for centralised critics.

    **Reward**: the sum of the named terms of :mod:`herdsim.envs.benchmark.tasks` — cohesion, separation,
    uniformity, alignment, effort, connectivity (team), altitude, termination and the ``alive`` bonus — each
    reported in ``infos[agent]["reward_terms"]``; every penalty is a weight (``rewards``) times a dimensionless
    value in [−1, 0], with its scale in that module's docstring (cohesion: the distance to the target centre
    over twice the compact radius, pulling until the swarm is packed; separation and uniformity: over d_safe),
    and ``alive`` is +weight on every step a drone stays in the episode. Its optimum is that of the
    normalised score of :mod:`herdsim.envs.benchmark.score` (0 = idle, 1 = the shepherding scheme).

    **Tasks** (``task``): ``aggregate`` (one integrated, uniform, stable swarm), ``track`` (follow a
    straight-then-circle reference known to 1/5 of the drones), ``mission`` (MuJoCo: take-off and climb
    in batches, then aggregate, then fly to a target at 2 m/s; point mass: aggregate, then fly).

    **Episode end**: a drone terminates on a crash (non-finite state; MuJoCo: upside down, or back near the floor
    after having flown), a collision (two drones within ``termination.collision_distance`` in 3-D), on leaving the
    arena (``termination.arena_radius``, ``termination.ceiling``) or on a scheduled failure (``failures``; no
    termination penalty); ``infos[agent]["termination_cause"]`` says which. All live drones are truncated after
    ``episode_seconds`` (default: the task's, 30 / 60 / 60–90 s), with ``infos[agent]["truncation_reason"] =
    "time_limit"``; if the MuJoCo simulation diverges, the step is undone and every live drone is truncated with the
    reason there instead (last observation, zero reward). The swarm metrics
    (:func:`herdsim.envs.benchmark.metrics.snapshot` of the live drones, undefined ones left out, plus ``alive``) are
    in ``infos[agent]["metrics"]`` on the last step (and every ``metrics_every`` steps if set).

    **Arguments**: the fields of :class:`~herdsim.envs.swarm_env.SwarmEnvConfig` as keywords — backend, n_drones,
    task, scenario, action_type, control_rate_hz, episode_seconds, seed, render_mode, render_size, max_acceleration,
    altitude, sensing_range, n_sectors, scale, negotiation, rewards, termination, metrics_every, flight, comms,
    sensing, failures, wind, vehicles, invalid_actions — or ``config=SwarmEnvConfig(...)`` (keywords override it).
    Invalid values raise ``ValueError`` naming the field. Bad actions (unknown agents, wrong shape or dtype, NaN /
    inf) raise ``ValueError`` naming the agent and change nothing; ``invalid_actions="clip"`` replaces NaN by 0 and
    ±inf by the bound instead, with one warning. ``render()`` returns an RGB array with ``render_mode="rgb_array"``
    (MuJoCo: the renderer of ``herdsim fly``; point mass: a top-down image).

    **Version history**: v0 — first release; the cohesion term lost its dead zone inside the compact radius and
    uniformity is measured over d_safe instead of the mean spacing (issue 12: standing still had scored close to
    aggregating).
    """

    metadata: ClassVar[dict] = {"name": "herdsim_swarm_v0", "render_modes": ["rgb_array"],
                                "is_parallelizable": True, "render_fps": 25}

    def __init__(self, config: SwarmEnvConfig | None = None, **kwargs: Any) -> None:
        self.config = SwarmEnvConfig.from_kwargs(checked_config(config), **kwargs)
        self.core = SingleWorldCore(self.config)
        self.render_mode = self.config.render_mode
        self.metadata = {**type(self).metadata, "render_fps": self.config.control_rate_hz}
        self.possible_agents = [f"drone_{i}" for i in range(self.config.n_drones)]
        self.agents: list[str] = []
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        self._rng: np.random.Generator | None = None
        low, high = self.core.state_bounds()
        self.state_space = spaces.Box(low, high, dtype=np.float32)

    @functools.cache  # noqa: B019 - parallel_api_test asserts the same object comes back per agent
    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(self.core.obs_low, self.core.obs_high, dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Box:
        return spaces.Box(self.core.action_low, self.core.action_high, dtype=np.float32)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(check_seed("reset(seed)", seed))
        elif self._rng is None:
            self._rng = np.random.default_rng(self.config.seed)
        obs, info = self.core.reset(self._rng)
        self.agents = self.possible_agents[:]
        shared = dict(info)
        return ({a: obs[i] for i, a in enumerate(self.agents)},
                {a: {**shared} for a in self.agents})

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        """Step all live drones at once; a live drone missing from ``actions`` gets the zero action.

        Unknown agent names, an action of the wrong shape or dtype, NaN or inf raise ``ValueError`` naming
        the agent, and nothing changes (see ``invalid_actions`` for replacing NaN / inf instead).
        """
        if not self.agents:
            raise RuntimeError("step() called on an ended episode: call reset() first")
        core = self.core
        if type(actions) is not dict and not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict of agent name -> action, got {type(actions).__name__}")
        if len(actions) == core.n and list(actions) == self.possible_agents:  # every drone, in order
            stacked = self._stack_actions(actions)
        else:
            stacked = np.zeros((core.n, core.act_dim))
            if actions:
                try:
                    index = [self._index[a] for a in actions]
                except KeyError:
                    unknown = [a for a in actions if a not in self._index]
                    raise ValueError(f"actions for unknown agents {sorted(map(repr, unknown))}; agents are "
                                     f"drone_0 … drone_{core.n - 1}") from None
                stacked[index] = self._stack_actions(actions)
        result = core.step(stacked)
        acting = self.agents
        idx = np.flatnonzero(result.acted)  # the drones of ``acting``, in the same (index) order
        every = idx.size == core.n
        terms = result.terms.T  # (n, terms), in REWARD_TERMS order
        obs_rows, reward, terminated = ((result.obs, result.reward, result.terminated) if every else
                                        (result.obs[idx], result.reward[idx], result.terminated[idx]))
        # the hot path of the API: every agent's dicts built by map (lengths match by construction)
        term_dicts = map(dict, map(zip, itertools.repeat(REWARD_TERMS), (terms if every else terms[idx]).tolist()))
        infos = {a: {"reward_terms": t} for a, t in zip(acting, term_dicts, strict=False)}
        for k in np.flatnonzero(terminated):
            cause = next(c for c in TERMINATION_CAUSES if result.causes[c][idx[k]])
            infos[acting[k]]["termination_cause"] = cause
        if result.info:
            for info in infos.values():
                info.update(result.info)
        done = terminated.tolist()
        self.agents = [] if result.truncated else [a for a, d in zip(acting, done, strict=True) if not d]
        return (dict(zip(acting, obs_rows, strict=False)), dict(zip(acting, reward.tolist(), strict=False)),
                dict(zip(acting, done, strict=False)), dict.fromkeys(acting, result.truncated), infos)

    def _stack_actions(self, actions: Mapping[str, Any]) -> np.ndarray:
        """``(len(actions), act_dim)`` array of the per-agent actions; ``ValueError`` naming a bad one."""
        k = self.core.act_dim
        values = list(actions.values())
        try:
            arr = np.asarray(values)
        except ValueError:  # ragged: find the culprit below
            arr = None
        # a bool array among float ones would be upcast silently: only all-numeric arrays take the fast path
        if (arr is not None and arr.dtype.kind in "iuf" and arr.shape == (len(actions), k)
                and set(map(type, values)) == {np.ndarray}
                and all(d.kind in "iuf" for d in set(map(_DTYPE, values)))):  # C loops over the agents
            return arr
        for agent, value in actions.items():
            checked_action(agent, value, k, finite=False)
        return np.asarray([np.asarray(v, dtype=float) for v in values])



def checked_config(config: object) -> SwarmEnvConfig | None:
    """``config`` itself if it is a :class:`SwarmEnvConfig` or None, else ``ValueError`` naming it."""
    if config is not None and not isinstance(config, SwarmEnvConfig):
        raise ValueError(f"config = {config!r} is invalid: it must be a SwarmEnvConfig or None (or pass the "
                         "fields as keywords)")
    return config


def has_bool(value: object) -> bool:
    """True where a (nested) list or tuple holds a Python or NumPy bool (which NumPy would take as 0 / 1)."""
    if isinstance(value, (bool, np.bool_)):
        return True
    return isinstance(value, (list, tuple)) and any(map(has_bool, value))


def checked_action(agent: str, value: object, k: int, finite: bool = True) -> np.ndarray:
    """One agent's action as a ``(k,)`` float array, or ``ValueError`` naming ``agent`` and the problem.

    Rejects ragged or non-numeric values, bools (a bool dtype, or a bool inside a list), a shape other than
    ``(k,)`` and, with ``finite``, NaN or inf.
    """
    if value is None:
        raise ValueError(f"action of {agent!r} is None: a live agent needs a ({k},) array (None is for an agent "
                         "that is done)")
    try:
        one = np.asarray(value)
    except ValueError as err:
        raise ValueError(f"action of {agent!r} is not a numeric array: {err}") from None
    if one.dtype.kind not in "iuf" or has_bool(value):
        got = "bools" if one.dtype.kind in "iuf" else f"dtype {one.dtype}"
        raise ValueError(f"action of {agent!r} must hold real numbers (int or float), got {got}")
    if one.shape != (k,):
        raise ValueError(f"action of {agent!r} must have shape ({k},), got {one.shape}")
    one = one.astype(float)
    if finite and not np.isfinite(one).all():
        raise ValueError(f"action of {agent!r} contains NaN or inf; nothing was changed "
                         "(invalid_actions='clip' replaces them instead)")
    return one


class HerdAECEnv(parallel_to_aec_wrapper):
    """PettingZoo's own ``parallel_to_aec`` conversion of :class:`HerdParallelEnv`, checking each action
    on the turn that passes it.

    The converter only collects actions until the last agent's turn, so a bad action of ``drone_0`` would
    surface only then, blamed on the last agent, and stay queued for every later call. Here each live
    agent's action is checked first (``ValueError`` naming the agent: wrong shape, non-real or bool values,
    NaN / inf unless ``invalid_actions="clip"``); nothing changes and the same agent is still to act.
    """

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if not (self.terminations[agent] or self.truncations[agent]):  # a dead agent's turn takes None
            core = self.env.core
            action = checked_action(agent, action, core.act_dim, finite=core.config.invalid_actions == "raise")
        before = self._actions.get(agent)
        try:
            super().step(action)
        except Exception:
            if agent in self._actions:  # the parallel step refused: the queued action is withdrawn
                self._actions[agent] = before
            raise


def parallel_env(**config: Any) -> HerdParallelEnv:
    """The native parallel environment (keyword arguments: the fields of ``SwarmEnvConfig``)."""
    return HerdParallelEnv(**config)


def env(**config: Any) -> OrderEnforcingWrapper:
    """The AEC form: PettingZoo's own ``parallel_to_aec`` conversion (:class:`HerdAECEnv`, which checks each
    action on its own turn) inside its order-enforcing wrapper, as ``parallel_to_aec`` returns it."""
    return OrderEnforcingWrapper(HerdAECEnv(HerdParallelEnv(**config)))
