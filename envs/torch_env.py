"""A native TorchRL environment: ``n_worlds`` independent swarms stepped together by one batched core.

    import herdsim.envs
    env = herdsim.envs.torchrl_env(n_worlds=32, n_drones=20)   # an EnvBase with batch_size=[32]
    env.set_seed(0)                                            # world i draws from seed 0 + i
    td = env.rollout(500, break_when_any_done=False)           # worlds whose episode ends reset on their own
    td["next", "drones", "reward"].shape                       # (32, 500, 20, 1)

``herdsim.envs.torchrl_env`` is a lazy factory in the package: importing ``herdsim.envs`` does not import
torch, the first call does (the module is ``torch_env`` so that its name never shadows the factory).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from herdsim.envs.core import SwarmCore
from herdsim.envs.swarm_env import SwarmEnvConfig, check_seed

GROUP = "drones"
"""The one agent group: every drone of a world is an agent of it, in index order (``drone_0`` … ``drone_{n-1}``)."""


class HerdTorchRLEnv(EnvBase):
    """Drone swarms (Sun, Gu & Lü 2024) as a batched multi-agent TorchRL env. Version 0.

    ``n_worlds`` (B) independent worlds of ``n_drones`` (N) drones, stepped by one
    :class:`~herdsim.envs.core.SwarmCore`; after ``set_seed(s)`` world w is world w of the Gymnasium vector
    env (:class:`~herdsim.envs.vector_env.HerdVectorEnv`) after ``reset(seed=s)`` and the PettingZoo env
    after ``reset(seed=s + w)``: the same observations, dynamics and rewards (tested bit for bit; the vector
    env ends a world's episode at its first loss, this env goes on without the lost drones). It follows
    TorchRL's multi-agent conventions (those of ``VmasEnv`` and ``PettingZooWrapper(use_mask=True,
    done_on_any=False)``): one nested group ``"drones"`` with the agent dimension after the batch,
    per-agent and env-level done keys, and a root ``"state"`` for centralised critics (as
    ``PettingZooWrapper(return_state=True)``; BenchMARL reads it there).

    **Specs** (``batch_size = [B]``; swarm units; A = ``act_dim``, S = ``STATE_PER_DRONE · N + 3``):

    ================================ ============ ======== ==================================================
    key                              shape        dtype    content
    ================================ ============ ======== ==================================================
    ("drones", "action")             (B, N, A)    float32  Bounded by the core's action box (``action_type``;
                                                           acceleration: ±max_acceleration m/s², A = 2);
                                                           clipped there; rows of dead drones are ignored
    ("drones", "observation")        (B, N, 41)   float32  Bounded by the observation layout (m = 6 sectors:
                                                           the PettingZoo env's 41 entries; obs[..., 4:6] is
                                                           the negotiated-centre offset p̂ − p); zero rows
                                                           for dead drones
    ("drones", "mask")               (B, N)       bool     the drone is alive (still in its episode)
    ("drones", "reward")             (B, N, 1)    float32  each drone's reward of the step (0 for a drone
                                                           that was already dead)
    ("drones", "done")               (B, N, 1)    bool     terminated | truncated
    ("drones", "terminated")         (B, N, 1)    bool     the drone has left its episode (crash,
                                                           collision, out of the arena, failure)
    ("drones", "truncated")          (B, N, 1)    bool     the drone was alive when its world's episode was
                                                           cut (time limit, or a diverged simulation)
    "state"                          (B, S)       float32  :meth:`SwarmCore.state`: per drone p − c, v,
                                                           z − z_ref, p̂ − p, v̂ − v, alive; then v_c and the
                                                           elapsed fraction of the episode
    "done" / "terminated" /          (B, 1)       bool     the world's episode is over: terminated when no
    "truncated"                                            drone is left, truncated at the time limit; done =
                                                           either (the core's ``ended``)
    ================================ ============ ======== ==================================================

    **Reward**: the sum of the named terms of :mod:`herdsim.envs.benchmark.tasks` (cohesion, separation, uniformity,
    alignment, effort, connectivity, altitude, termination), per drone, as the other envs give them.

    **Done semantics**: a drone that terminates in a step gets that step's reward and ``done = terminated =
    True`` with ``mask = False`` (its observation row is the core's: zero from that step on); from then on,
    until its world resets, its ``mask`` stays False, its ``done`` and ``terminated`` stay True, its reward
    is 0 and its observation row is zero (it has left every graph and the negotiation; the others fly on).
    The mask of a step's input says which drones acted in it, its ``next`` mask which are still in.
    Losing drones does not end a world's episode (as ``PettingZooWrapper(done_on_any=False)``): a world
    is done when the core says it ended, that is at its time limit or when every drone is done (no drone
    left), and the two choices coincide.
    ``allow_done_after_reset`` is False: a reset world always starts with every drone live.

    **Resets**: ``reset()`` starts new episodes in every world; with a ``"_reset"`` mask ``(B, 1)`` (as
    TorchRL's rollouts and collectors pass it for the done worlds; a group mask ``("drones", "_reset")``
    counts for its world) only those worlds are reset (:meth:`SwarmCore.reset_worlds`) and the others are
    left exactly as they were. Step a world whose episode ended without resetting it: ``RuntimeError``.

    **Seeding**: ``set_seed(s)`` gives world i the generator ``numpy.random.default_rng(s + i)`` (as the
    Gymnasium vector env's ``reset(seed=s)``); the next reset draws every world's episode from it and each
    later reset of a world goes on with that world's generator. Without ``set_seed`` the config's ``seed``
    (or fresh entropy) is used at the first reset. Same seed, same actions: the same rollout, bit for bit.

    **Arguments**: ``n_worlds`` (1 to :data:`~herdsim.envs.core.MAX_WORLDS`), ``device`` (outputs are made
    on the CPU and moved there) and the fields of :class:`~herdsim.envs.swarm_env.SwarmEnvConfig` (or
    ``config=``). The lossy radio and noisy sensing need ``n_worlds = 1`` (the core's rule).

    **Version history**: v0 — first release.
    """

    def __init__(self, n_worlds: int = 1, config: SwarmEnvConfig | None = None, device: Any = "cpu",
                 **kwargs: Any) -> None:
        self.config = SwarmEnvConfig.from_kwargs(config, **kwargs)
        self.core = SwarmCore(self.config, n_worlds=n_worlds)
        b, n = self.core.n_worlds, self.core.n
        self.n_worlds, self.n_drones = b, n
        super().__init__(device=device, batch_size=torch.Size([b]), allow_done_after_reset=False)
        self._cpu = self.device is None or self.device.type == "cpu"
        self.group_map = {GROUP: [f"drone_{i}" for i in range(n)]}
        """TorchRL's MARL group map (as ``VmasEnv`` and ``PettingZooWrapper`` have it): one group of every drone."""
        self._make_specs()
        self._rngs: list[np.random.Generator] | None = None
        self._obs = np.zeros((b, n, self.core.obs_dim), dtype=np.float32)
        self._truncated = np.zeros(b, dtype=bool)
        self.is_closed = False

    # --- specs ---------------------------------------------------------------------------------------

    def _make_specs(self) -> None:
        core, dev = self.core, self.device
        b, n = self.n_worlds, self.n_drones

        def box(low: np.ndarray, high: np.ndarray, shape: tuple[int, ...]) -> Bounded:
            return Bounded(low=torch.as_tensor(low).expand(shape).clone(),
                           high=torch.as_tensor(high).expand(shape).clone(), shape=shape, dtype=torch.float32,
                           device=dev)

        def flag(shape: tuple[int, ...]) -> Categorical:
            return Categorical(n=2, shape=torch.Size(shape), dtype=torch.bool, device=dev)

        state_low, state_high = core.state_bounds()
        self.full_observation_spec = Composite(
            {GROUP: Composite({"observation": box(core.obs_low, core.obs_high, (b, n, core.obs_dim)),
                               "mask": flag((b, n))}, shape=(b, n), device=dev),
             "state": box(state_low, state_high, (b, core.state_size))},
            shape=(b,), device=dev)
        self.full_action_spec = Composite(
            {GROUP: Composite({"action": box(core.action_low, core.action_high, (b, n, core.act_dim))},
                              shape=(b, n), device=dev)}, shape=(b,), device=dev)
        self.full_reward_spec = Composite(
            {GROUP: Composite({"reward": Unbounded(shape=(b, n, 1), dtype=torch.float32, device=dev)},
                              shape=(b, n), device=dev)}, shape=(b,), device=dev)
        self.full_done_spec = Composite(
            {"done": flag((b, 1)), "terminated": flag((b, 1)), "truncated": flag((b, 1)),
             GROUP: Composite({"done": flag((b, n, 1)), "terminated": flag((b, n, 1)),
                               "truncated": flag((b, n, 1))}, shape=(b, n), device=dev)},
            shape=(b,), device=dev)

    # --- seeding, reset, step ------------------------------------------------------------------------

    def _set_seed(self, seed: int | None) -> None:
        """World i gets ``default_rng(seed + i)`` (None: fresh entropy per world); used from the next reset."""
        if seed is None:
            self._rngs = [np.random.default_rng() for _ in range(self.n_worlds)]
        else:
            seed = check_seed("seed", seed)
            self._rngs = [np.random.default_rng(seed + i) for i in range(self.n_worlds)]

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        if self._rngs is None:
            self._set_seed(self.config.seed)
        worlds = self._worlds_to_reset(tensordict)
        if worlds is None:
            self._obs = self.core.reset(self._rngs)[0].copy()
            self._truncated[:] = False
        elif worlds.size:
            obs, _ = self.core.reset_worlds(worlds, [self._rngs[w] for w in worlds])
            self._obs = self._obs.copy()  # the last step's tensors may still be held by the caller
            self._obs[worlds] = obs
            self._truncated[worlds] = False
        return self._pack(self._obs, None)

    def _worlds_to_reset(self, tensordict: TensorDictBase | None) -> np.ndarray | None:
        """The worlds a partial reset asks for ((k,) int64), or None for all of them (also before the first
        reset: every world needs an episode)."""
        if tensordict is None or self.core.episodes is None:
            return None
        mask = tensordict.get("_reset", None)
        if mask is None:
            mask = tensordict.get((GROUP, "_reset"), None)
        if mask is None:
            return None
        mask = mask.reshape(self.n_worlds, -1).any(-1)
        if bool(mask.all()):
            return None
        return np.flatnonzero(mask.cpu().numpy())

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get((GROUP, "action"))
        result = self.core.step(action.detach().cpu().numpy())
        self._obs = result.obs
        self._truncated = result.truncated.copy()
        return self._pack(result.obs.copy(), result.reward)

    def _pack(self, obs: np.ndarray, reward: np.ndarray | None) -> TensorDictBase:
        """The output tensordict from the core's current state (no loop over worlds or drones)."""
        alive = self.core.alive.copy()                       # (B, N)
        terminated = ~alive
        truncated = self._truncated[:, None] & alive
        world_truncated = self._truncated[:, None]           # (B, 1)
        world_terminated = terminated.all(axis=1, keepdims=True)
        group = {
            "observation": torch.from_numpy(obs),
            "mask": torch.from_numpy(alive),
            "done": torch.from_numpy((terminated | truncated)[..., None]),
            "terminated": torch.from_numpy(terminated[..., None]),
            "truncated": torch.from_numpy(truncated[..., None]),
        }
        if reward is not None:
            group["reward"] = torch.from_numpy(reward.astype(np.float32)[..., None])
        out = TensorDict(
            {GROUP: TensorDict(group, batch_size=(self.n_worlds, self.n_drones)),
             "state": torch.from_numpy(self.core.state()),
             "done": torch.from_numpy(world_terminated | world_truncated),
             "terminated": torch.from_numpy(world_terminated),
             "truncated": torch.from_numpy(world_truncated.copy())},
            batch_size=(self.n_worlds,))
        return out if self._cpu else out.to(self.device)

    # --- extras --------------------------------------------------------------------------------------

    def render(self, world: int = 0) -> np.ndarray:
        """``(height, width, 3)`` uint8 frame of ``world`` (see :meth:`SwarmCore.render`)."""
        return self.core.render(world)

    def close(self, *, raise_if_closed: bool = True) -> None:
        if not self.is_closed:
            self.core.close()
        self.is_closed = True

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(n_worlds={self.n_worlds}, n_drones={self.n_drones}, "
                f"backend={self.config.backend!r}, task={self.config.task!r}, device={self.device})")


def torchrl_env(n_worlds: int = 1, **config: Any) -> HerdTorchRLEnv:
    """The native TorchRL env of ``n_worlds`` worlds (keyword arguments: ``device``, ``config`` and the fields
    of ``SwarmEnvConfig``); see :class:`HerdTorchRLEnv`."""
    return HerdTorchRLEnv(n_worlds=n_worlds, **config)


__all__ = ["GROUP", "HerdTorchRLEnv", "torchrl_env"]
