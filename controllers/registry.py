"""The named swarm laws: one registry the CLI, the benchmark and the tests iterate over."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from herdsim.controllers.base import SwarmController
from herdsim.controllers.earlier_law import EarlierLawController
from herdsim.controllers.olfati import OlfatiController, OlfatiParams
from herdsim.controllers.shepherding import ShepherdingController


@dataclass(frozen=True)
class ControllerEntry:
    """A registered law: how to build it and how to label it in tables and figures."""

    factory: Callable[[], SwarmController]
    label: str
    description: str


CONTROLLERS: dict[str, ControllerEntry] = {
    "shepherding": ControllerEntry(
        ShepherdingController, "shepherding (Sun et al. 2024)",
        "negotiated virtual centre + line-of-sight herding roles (the paper's scheme)"),
    "olfati": ControllerEntry(
        OlfatiController, "Olfati-Saber Alg. 1", "Olfati-Saber 2006 Algorithm 1 (no gamma-agent)"),
    "olfati2": ControllerEntry(
        lambda: OlfatiController(OlfatiParams(algorithm=2)), "Olfati-Saber Alg. 2",
        "Olfati-Saber 2006 Algorithm 2 (gamma-agent known to all)"),
    "earlier_law": ControllerEntry(
        EarlierLawController, "[11]-reconstructed",
        "the authors' earlier law [11], RECONSTRUCTED from the paper (SPEC §6.2): unverified"),
}


def make_controller(name: str) -> SwarmController:
    """A fresh controller by registry name; ``ValueError`` listing the valid names otherwise."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}: choose one of {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name].factory()
