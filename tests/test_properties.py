"""Property tests (hypothesis) of the swarm laws on arbitrary inputs: finite in, finite out; relabelling the
robots relabels the output; with saturation on, every ‖u_i‖ respects the limit."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from herdsim.controllers.base import as_state
from herdsim.controllers.comms import CommsParams, LossyNegotiator
from herdsim.controllers.earlier_law import EarlierLawController, EarlierLawParams
from herdsim.controllers.olfati import OlfatiController, OlfatiParams
from herdsim.controllers.sensing import SensingModel, SensingParams
from herdsim.controllers.shepherding import ShepherdingController, ShepherdingParams

DT = 0.01
PROPERTY = settings(max_examples=75, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow])

DETERMINISTIC = {
    "shepherding": lambda a: ShepherdingController(ShepherdingParams(max_acceleration=a)),
    "shepherding_as_printed": lambda a: ShepherdingController(
        ShepherdingParams(repulsion="as_printed", alignment="as_printed", max_acceleration=a)),
    "olfati": lambda a: OlfatiController(OlfatiParams(max_acceleration=a)),
    "olfati_alg2": lambda a: OlfatiController(OlfatiParams(algorithm=2, max_acceleration=a)),
    "earlier_law": lambda a: EarlierLawController(EarlierLawParams(max_acceleration=a)),
    "earlier_law_metric": lambda a: EarlierLawController(
        EarlierLawParams(neighbours="metric", max_acceleration=a)),
}
"""Laws whose output is a function of the state (no random draws)."""

RANDOMISED = {
    "shepherding_lossy": lambda a: ShepherdingController(
        ShepherdingParams(max_acceleration=a),
        negotiator=LossyNegotiator(comms=CommsParams(loss=0.3, delay=0.003, bandwidth=3),
                                   rng=np.random.default_rng(0))),
    "shepherding_sensed": lambda a: ShepherdingController(
        ShepherdingParams(max_acceleration=a),
        sensing=SensingModel(SensingParams(0.2, 0.2, 0.2, 0.2, field_of_view=4.0), np.random.default_rng(0))),
}
"""The shepherding law over an imperfect network and with noisy, limited sensing."""

ALL = {**DETERMINISTIC, **RANDOMISED}


@st.composite
def adversarial_swarms(draw):
    """2–40 robots in a box of 0.5–100 m (coincident robots allowed), velocities up to 20 m/s per axis."""
    n = draw(st.integers(2, 40))
    box = draw(st.floats(0.5, 100.0))
    unit = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
    p = draw(arrays(np.float64, (n, 2), elements=unit)) * box
    speed = st.floats(-20.0, 20.0, allow_nan=False, allow_infinity=False)
    v = draw(arrays(np.float64, (n, 2), elements=speed))
    return as_state(p, v)


@st.composite
def generic_swarms(draw):
    """2–40 robots from a continuous distribution (no ties in distance or bearing) and a relabelling."""
    n = draw(st.integers(2, 40))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    box = draw(st.floats(2.0, 40.0))
    state = as_state(rng.uniform(-box, box, (n, 2)), rng.normal(0.0, 2.0, (n, 2)))
    return state, np.asarray(draw(st.permutations(range(n))))


def run(controller, state, steps=2):
    """Reset at ``state`` and return the accelerations of ``steps`` calls (the state held fixed)."""
    controller.reset(state)
    return [controller(state, DT) for _ in range(steps)]


@pytest.mark.parametrize("name", sorted(ALL))
@PROPERTY
@given(state=adversarial_swarms())
def test_finite_inputs_give_finite_outputs(name, state):
    for u in run(ALL[name](None), state):
        assert u.shape == state.positions.shape
        assert np.all(np.isfinite(u))


@pytest.mark.parametrize("name", sorted(DETERMINISTIC))
@PROPERTY
@given(swarm=generic_swarms())
def test_relabelling_the_robots_relabels_the_output(name, swarm):
    state, perm = swarm
    permuted = as_state(state.positions[perm], state.velocities[perm])
    controller, relabelled = DETERMINISTIC[name](None), DETERMINISTIC[name](None)
    for u, u_perm in zip(run(controller, state), run(relabelled, permuted), strict=True):
        scale = max(1.0, float(np.abs(u).max()))
        np.testing.assert_allclose(u_perm, u[perm], rtol=1e-9, atol=1e-10 * scale)
    if controller.herding is not None:
        np.testing.assert_array_equal(relabelled.herding, controller.herding[perm])


@pytest.mark.parametrize("name", sorted(ALL))
@PROPERTY
@given(state=adversarial_swarms(), limit=st.floats(0.05, 20.0))
def test_saturation_bounds_every_output(name, state, limit):
    for u in run(ALL[name](limit), state):
        assert np.all(np.isfinite(u))
        assert np.linalg.norm(u, axis=1).max() <= limit * (1.0 + 1e-12)
