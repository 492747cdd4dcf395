"""One batched interface for scripted and learned policies: ``(n, obs_dim)`` observations in,
``(n, act_dim)`` actions out (STYLE §12).

    policy = ShepherdingPolicy()
    policy.reset(view)                 # once per episode (view: the env's SwarmView; may be None)
    actions = policy(obs, view)        # every step; obs (n, obs_dim) float32 -> actions (n, 2)

A policy whose ``reads_view`` is False is called with ``view=None`` by the runners (building a view copies the
swarm state, about 20 µs a step at n = 50); :func:`reads_view` says which, True for a policy without the flag.

A learned policy is any object with this call shape. What each scripted policy reads:

- :class:`ShepherdingPolicy`: the local observation only (layout in
  :mod:`herdsim.controllers.observation_layout`): sector neighbours, the negotiated centre offsets and â,
  the herding flag. It reproduces :class:`~herdsim.controllers.shepherding.ShepherdingController` up to
  float32 rounding (``from_state=True``: bit for bit, from the env's full state).
- :class:`ControllerPolicy` (Olfati-Saber, the [11] reconstruction): the full state in the env's
  :class:`SwarmView`, because those laws sum over *all* metric neighbours within their range (not only
  the m line-of-sight ones the observation holds), and Olfati's Algorithm 2 knows the reference.
- :class:`RandomPolicy`: nothing (uniform actions in the action box).

Outputs are the laws' raw accelerations (swarm units, m/s²); the env clips them to its action box.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Protocol, runtime_checkable

import numpy as np

from herdsim.controllers.base import PAPER, Reference, SwarmController, SwarmSpec, SwarmState
from herdsim.controllers.earlier_law import EarlierLawController, EarlierLawParams
from herdsim.controllers.graph import NeighbourGraph
from herdsim.controllers.graph_kernels import shepherding_on_observations
from herdsim.controllers.negotiation import VirtualCentre
from herdsim.controllers.observation_layout import ObservationLayout
from herdsim.controllers.olfati import OlfatiController, OlfatiParams
from herdsim.controllers.shepherding import (
    ShepherdingParams,
    hold_roles,
    shepherding_acceleration,
)


@dataclass(frozen=True, eq=False)
class SwarmView:
    """The full swarm state an env exposes to state-based scripted policies (swarm units).

    Attributes:
        positions: ``(n, 2)`` horizontal positions, m.
        velocities: ``(n, 2)`` horizontal velocities, m/s.
        alive: ``(n,)`` bool, drones still in the episode.
        time: s since the episode start.
        dt: control period, s.
        informed: ``(n,)`` bool, drones that know ``reference``.
        reference: the episode's reference, or None.
        centre: the negotiated estimates p̂, v̂, â (``(n, 2)`` each) that the current observation holds, or
            None where the env does not give them.
        los: the line-of-sight graph of the current observation over the world's n drones (local indices),
            or None (not given, or drones sense with noise: their sectors come from measurements).
        herding: ``(n,)`` bool role flags ς of the current observation's line-of-sight test, or None.
    """

    positions: np.ndarray
    velocities: np.ndarray
    alive: np.ndarray
    time: float
    dt: float
    informed: np.ndarray
    reference: Reference | None = None
    centre: VirtualCentre | None = None
    los: NeighbourGraph | None = None
    herding: np.ndarray | None = None


@runtime_checkable
class Policy(Protocol):
    """Batched policy: all agents' observations in, all agents' actions out."""

    name: str

    def reset(self, view: SwarmView | None = None) -> None:
        """Start an episode (scripted policies with memory use ``view``; others ignore it)."""
        ...

    def __call__(self, obs: np.ndarray, view: SwarmView | None = None) -> np.ndarray:
        """``(n, obs_dim)`` observations → ``(n, act_dim)`` actions."""
        ...


def reads_view(policy: Policy) -> bool:
    """Whether ``policy`` reads the ``view`` argument on its steps (its ``reads_view``; True when it has none)."""
    return bool(getattr(policy, "reads_view", True))


def _require_view(view: SwarmView | None, who: str) -> SwarmView:
    if view is None:
        raise ValueError(f"{who} reads the full swarm state: call it as policy(obs, view) with the env's "
                         "SwarmView (core.view())")
    return view


class ShepherdingPolicy:
    """The shepherding law (eq. 12) computed from each drone's local observation alone.

    Per drone, with the sector neighbours k (present only), r_k = ‖rel_pos_k‖:

        u = Σ_k F(r_k)/r_k · rel_pos_k                  (f_inter, eq. 13)
          + κ3 ς (p̂ − p) + κ4 (v̂ − v) + â              (f_herd, eq. 14)
          + Σ_k ã(r_k) · rel_vel_k                     (f_align, eq. 15: −ã (v_i − v_j))

    The float32 observation and the sum over sectors (not over neighbour indices) round differently
    from :class:`~herdsim.controllers.shepherding.ShepherdingController` (relative differences ~1e-6 per
    step, which a long closed-loop run amplifies). ``from_state=True`` evaluates the controller's own
    formula instead, in float64 on the env's negotiated centre, line-of-sight graph and roles
    (``view.centre``, ``view.los``, ``view.herding``): bit for bit the controller on the same state (the
    paper's study, :func:`herdsim.envs.study.simulate`; exact sensing only).

    Args:
        params: law parameters (use the env's r_s and m: ``ShepherdingParams(r_s=config.sensing_range)``).
        layout: the observation layout (default: m = ``params.n_sectors``).
        from_state: read the view instead of the observation; the actions are then float64.
    """

    name = "shepherding"

    def __init__(
        self, params: ShepherdingParams | None = None, layout: ObservationLayout | None = None, *,
        from_state: bool = False,
    ) -> None:
        self.from_state = bool(from_state)
        self.params = params or ShepherdingParams()
        self.layout = layout or ObservationLayout(self.params.n_sectors)
        if self.layout.n_sectors != self.params.n_sectors:
            raise ValueError(f"the layout has {self.layout.n_sectors} sectors but the law uses "
                             f"n_sectors = {self.params.n_sectors}")
        self._gains, *variants = self.params.kernel_arguments()
        self._columns = (self.layout.slices["herding"].start, self.layout.sector_columns,
                         self.layout.slices["centre_offset"].start)
        self._variants = tuple(variants)  # repulsion_squared, alignment_as_printed, limit
        self._roles: np.ndarray | None = None  # held roles ς (params.role_hold > 0 only)
        self._pending: np.ndarray | None = None

    @property
    def reads_view(self) -> bool:
        """The observation alone serves the law, unless it runs from the state or holds roles (dt from the view)."""
        return self.from_state or self.params.role_hold > 0.0

    def reset(self, view: SwarmView | None = None) -> None:
        """Stateless with the paper's law (the negotiation runs in the env, as each drone's communication
        layer); with ``params.role_hold > 0`` it forgets the held roles."""
        self._roles = self._pending = None

    def _held_roles(self, tested: np.ndarray, view: SwarmView | None) -> np.ndarray:
        """The roles through the hysteresis ``params.role_hold`` (as ``ShepherdingController``; dt from the view)."""
        dt = _require_view(view, "ShepherdingPolicy with role_hold > 0").dt
        if self._roles is None or self._roles.shape != tested.shape:
            self._roles, self._pending = tested, np.zeros(tested.shape[0])
        else:
            self._roles, self._pending = hold_roles(self._roles, self._pending, tested, dt, self.params.role_hold)
        return self._roles

    def __call__(self, obs: np.ndarray, view: SwarmView | None = None) -> np.ndarray:
        """``(n, obs_dim)`` → ``(n, 2)`` float32 accelerations, m/s² (``from_state``: float64 from the view)."""
        if self.from_state:
            return self._from_state(_require_view(view, "ShepherdingPolicy(from_state=True)"))
        obs = np.asarray(obs)
        lead = obs.shape[:-1]
        rows = np.ascontiguousarray(obs.reshape(-1, obs.shape[-1]), dtype=np.float64)
        herding_column, sector_columns, centre_column = self._columns
        herding = rows[:, herding_column].copy()
        if self.params.role_hold > 0.0:
            herding = self._held_roles(herding > 0.5, view).astype(np.float64)
        out = np.empty((rows.shape[0], 2), dtype=np.float32)
        shepherding_on_observations(rows, sector_columns, centre_column, herding, self._gains, *self._variants, out)
        return out.reshape(*lead, 2)

    def _from_state(self, view: SwarmView) -> np.ndarray:
        if view.centre is None or view.los is None or view.herding is None:
            raise ValueError("ShepherdingPolicy(from_state=True) needs the view's centre, los and herding "
                             "(core.view() with exact sensing)")
        herding = view.herding
        if self.params.role_hold > 0.0:
            herding = self._held_roles(herding, view)
        u = shepherding_acceleration(view.positions, view.velocities, view.los, herding, view.centre, self.params)
        u[~view.alive] = 0.0
        return u


class ControllerPolicy:
    """A shared-call-shape swarm law (Olfati-Saber, the [11] reconstruction) run on the env's full state.

    Only the live drones are passed to the law, so it must keep no per-drone memory between calls (true
    of Olfati-Saber and [11]; the shepherding law's negotiation memory is why it is read from the
    observation instead). Dead drones get zero actions.

    Args:
        controller: the law; its ``name`` becomes the policy's.
        dtype: dtype of the actions (float64 keeps the law's own output, bit for bit).
    """

    def __init__(self, controller: SwarmController, dtype: type = np.float32) -> None:
        self.controller = controller
        self.name = controller.name
        self.dtype = dtype

    def reset(self, view: SwarmView | None = None) -> None:
        view = _require_view(view, f"ControllerPolicy({self.name})")
        live = view.alive
        state = SwarmState(view.positions[live], view.velocities[live], view.time)
        reference = view.reference
        self.controller.reset(state, informed=view.informed[live] if reference else None, reference=reference)

    def __call__(self, obs: np.ndarray, view: SwarmView | None = None) -> np.ndarray:
        """The law's ``(n, 2)`` accelerations (``dtype``) at the view's state (zeros for dead drones)."""
        view = _require_view(view, f"ControllerPolicy({self.name})")
        live = view.alive
        u = np.zeros(view.positions.shape)
        if live.sum() >= 2:
            state = SwarmState(view.positions[live], view.velocities[live], view.time)
            u[live] = self.controller(state, view.dt)
        return u.astype(self.dtype, copy=False)


class RandomPolicy:
    """Uniform random actions in the box ``[low, high]`` (per drone), from an injected generator.

    Args:
        low, high: ``(act_dim,)`` bounds.
        n: number of drones.
        rng: the generator.
    """

    name = "random"
    reads_view = False

    def __init__(self, low: np.ndarray, high: np.ndarray, n: int, rng: np.random.Generator) -> None:
        self.low, self.high = np.asarray(low, dtype=np.float32), np.asarray(high, dtype=np.float32)
        self.n, self.rng = n, rng

    def reset(self, view: SwarmView | None = None) -> None:
        """Stateless."""

    def __call__(self, obs: np.ndarray, view: SwarmView | None = None) -> np.ndarray:
        return self.rng.uniform(self.low, self.high, (self.n, self.low.shape[0])).astype(np.float32)


def shepherding_policy(spec: SwarmSpec = PAPER) -> ShepherdingPolicy:
    """The shepherding scheme on the observation, with ``spec``'s r_b, r_s and sectors."""
    return ShepherdingPolicy(ShepherdingParams(r_b=spec.r_b, r_s=spec.r_s, n_sectors=spec.n_sectors))


def half_gain_shepherding_policy(spec: SwarmSpec = PAPER) -> ShepherdingPolicy:
    """The shepherding scheme with its four gains κ1–κ4 halved (a weaker tuning of the same law).

    Halving κ1 and κ2 together leaves the zero of the pair force, hence the lattice spacing, where it was;
    the halved κ1, κ3 and κ4 gather the swarm more slowly. Measured (point masses): the same end shape
    (``aggregate``, n = 20, 30 s, seeds 0–4: M2 5.1 m against 5.0 m), a larger mean M2 on the way (5.7 m
    against 5.5 m), normalised score 0.81–0.94 on n = 10, 8–10 s episodes of ``aggregate`` and ``track``.
    Scaling the law's *output* by 0.5 instead changes almost nothing: the law's raw accelerations mostly
    exceed the ±4 m/s² action box, which clips them either way. It is the known policy between ``idle`` and
    the scheme that tests the score's ordering.
    """
    p = ShepherdingParams(r_b=spec.r_b, r_s=spec.r_s, n_sectors=spec.n_sectors)
    return ShepherdingPolicy(replace(p, kappa1=p.kappa1 / 2, kappa2=p.kappa2 / 2, kappa3=p.kappa3 / 2,
                                     kappa4=p.kappa4 / 2))


def OlfatiPolicy(params: OlfatiParams | None = None, spec: SwarmSpec = PAPER) -> ControllerPolicy:
    """Olfati-Saber flocking (Algorithm 1 by default) as a full-state policy (interaction range r = r_s)."""
    return ControllerPolicy(OlfatiController(params or OlfatiParams(r=spec.r_s)))


def EarlierLawPolicy(spec: SwarmSpec = PAPER) -> ControllerPolicy:
    """The reconstructed law of [11] (label "[11]-reconstructed") as a full-state policy."""
    return ControllerPolicy(EarlierLawController(EarlierLawParams(r_safe=spec.r_b, r_comm=spec.r_s,
                                                                  n_sectors=spec.n_sectors)))


def scripted_policy(name: str, spec: SwarmSpec = PAPER) -> Policy:
    """A fresh scripted policy by name (a key of :data:`SCRIPTED_POLICIES`), built with ``spec``: pass the
    env's ``config.spec`` so that the policy's r_s and sectors are the env's."""
    if name not in SCRIPTED_POLICIES:
        raise ValueError(f"unknown scripted policy {name!r}: choose one of {', '.join(map(repr, SCRIPTED_POLICIES))}")
    return SCRIPTED_POLICIES[name](spec)


SCRIPTED_POLICIES: dict[str, Callable[[SwarmSpec], Policy]] = {
    "shepherding": shepherding_policy,
    "olfati": lambda spec=PAPER: OlfatiPolicy(spec=spec),
    "earlier_law": EarlierLawPolicy,
}
"""Scripted policies by name, each made from a :class:`~herdsim.controllers.base.SwarmSpec` (default: the
paper's); the random policy needs the action box."""
