"""The compiled built-in references equal the numpy formulas they replaced (``tests/oracles/reference_numpy.py``)
bit for bit: 2-D and 3-D, times before the start, on the straight segment, at the junctions and far along the
circle or after arrival, delayed ones; scalar and array calls keep their shapes; a batch of worlds samples
each world's own reference, and a user's reference (or a delay of a delay) still goes through its call."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles import reference_numpy as oracle

from herdsim.controllers.base import ReferenceSample
from herdsim.envs.benchmark.scenarios import Delayed, StraightLine, StraightThenCircle, ToTarget, reference_table
from herdsim.envs.benchmark.tasks import WorldReferences

finite = st.floats(-200.0, 200.0, allow_nan=False)
positive = st.floats(0.05, 50.0)


@st.composite
def references(draw):
    d = draw(st.sampled_from([2, 3]))
    start = np.array(draw(st.lists(finite, min_size=d, max_size=d)))
    other = np.array(draw(st.lists(finite, min_size=d, max_size=d)))
    kind = draw(st.sampled_from(["line", "circle", "target", "target_here"]))
    if kind == "line":
        ref = StraightLine(start, other / 10.0)
    elif kind == "circle":
        ref = StraightThenCircle(start, draw(positive), draw(st.floats(0.0, 60.0)), draw(positive))
    else:  # "target_here": target = start, arrival at t = 0
        ref = ToTarget(start, start if kind == "target_here" else other, draw(positive))
    return Delayed(ref, draw(st.floats(-10.0, 40.0))) if draw(st.booleans()) else ref


def _times(ref, extra):
    """Times that hit every branch: both sides of the circle's junction, of the arrival and of the delay."""
    inner = ref.reference if isinstance(ref, Delayed) else ref
    delay = ref.t0 if isinstance(ref, Delayed) else 0.0
    marks = [0.0, getattr(inner, "straight_time", 0.0), getattr(inner, "arrival_time", 0.0)]
    edges = [delay + m + e for m in marks for e in (-1e-9, 0.0, 1e-9)]
    return np.array(edges + list(extra))


@settings(max_examples=200, deadline=None)
@given(ref=references(), extra=st.lists(st.floats(-100.0, 500.0), min_size=1, max_size=20))
def test_compiled_references_equal_the_numpy_formulas(ref, extra):
    times = _times(ref, extra)
    got = ref(times)
    for field, want in zip(("position", "velocity", "acceleration"), oracle.sample(ref, times), strict=True):
        np.testing.assert_array_equal(getattr(got, field), want)
    scalar = ref(float(times[-1]))
    assert scalar.position.shape == (ref.kernel_row[2],)
    np.testing.assert_array_equal(scalar.velocity, oracle.sample(ref, float(times[-1]))[1])


@settings(max_examples=50, deadline=None)
@given(refs=st.lists(references(), min_size=1, max_size=4), seed=st.integers(0, 2**32 - 1))
def test_a_batch_of_worlds_samples_each_worlds_reference(refs, seed):
    dims = {int(r.kernel_row[2]) for r in refs}
    if len(dims) > 1:
        assert reference_table(refs) is None  # mixed dimensions cannot share one table
        return
    n, rng = 3, np.random.default_rng(seed)
    world_refs = WorldReferences(refs, n)
    assert world_refs.table is not None
    t = rng.uniform(-5.0, 80.0, len(refs))
    per_world = world_refs(t)
    clocks = rng.uniform(-5.0, 80.0, (4, 1)) + np.repeat(t, n)[None, :]  # (T, n_worlds n) per-robot clocks
    per_robot = world_refs(clocks)
    assert per_robot.position.shape == (4, 1 if len(refs) == 1 else len(refs) * n, dims.pop())
    dt, substeps = 0.05, 5
    samples = world_refs.substep_samples(t, dt, substeps)  # the negotiation's: (substeps, 1 or n_worlds n, d)
    assert samples[0].shape == (substeps, *per_robot.position.shape[1:])
    for w, ref in enumerate(refs):
        np.testing.assert_array_equal(per_world.position[w], oracle.sample(ref, t[w])[0])
        at_substeps = oracle.sample(ref, (dt / substeps) * np.arange(substeps) + t[w])
        for got, want in zip(samples, at_substeps, strict=True):
            np.testing.assert_array_equal(got[:, 0 if len(refs) == 1 else w * n], want)
        for robot in ([0] if len(refs) == 1 else range(w * n, (w + 1) * n)):
            np.testing.assert_array_equal(per_robot.velocity[:, robot], oracle.sample(ref, clocks[:, w * n])[1])


def test_references_without_a_compiled_row_are_called():
    """A user's reference has no ``kernel_row``: the batch calls it (and a delay of a delay, whose two
    subtractions the one delay slot cannot hold, too)."""
    calls = []

    def user(t):
        calls.append(t)
        return ReferenceSample(np.array([t, 0.0]), np.array([1.0, 0.0]), np.zeros(2))

    line = StraightLine(np.zeros(2), np.array([1.0, 0.0]))
    twice = Delayed(Delayed(line, 1.0), 2.0)
    assert twice.kernel_row is None
    np.testing.assert_array_equal(twice(np.array([5.0])).position, [[2.0, 0.0]])
    refs = WorldReferences([line, user], 2)
    assert refs.table is None
    sample = refs(np.array([3.0, 4.0]))
    np.testing.assert_array_equal(sample.position, [[3.0, 0.0], [4.0, 0.0]])
    assert calls == [4.0]
    p_t = refs.substep_samples(np.array([3.0, 4.0]), 0.1, 2)[0]  # per robot: (2 sub-steps, 2 worlds · 2, 2)
    np.testing.assert_allclose(p_t[:, :, 0], [[3.0, 3.0, 4.0, 4.0], [3.05, 3.05, 4.05, 4.05]])


def test_a_reference_row_is_read_only():
    row = ToTarget(np.zeros(2), np.ones(2)).kernel_row
    with pytest.raises(ValueError, match="read-only"):
        row[0] = 2.0


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), worlds=st.sampled_from([0, 1, 5]), n=st.sampled_from([2, 10, 50]),
       ground=st.sampled_from([0.0, 30.0]))
def test_the_take_off_schedule_equals_numpy(seed, worlds, n, ground):
    """``MissionTask.altitude_reference`` (compiled) against its numpy formula: before, during and after each
    batch's climb, drones starting above the cruise altitude, one episode (``worlds = 0``) and a batch."""
    from herdsim.envs.benchmark.tasks import Episode, Episodes, MissionTask

    rng = np.random.default_rng(seed)
    task = MissionTask(batch_size=3, batch_interval=1.5)

    def episode() -> Episode:
        e = task.episode(rng, n=n, scenario=None, r_s=8.4, altitude=20.0, ground=ground)
        e.positions[:, 2] += rng.uniform(0.0, 5.0, n)  # uneven start heights (some above 20 m when ground = 30)
        return e

    episodes = episode() if worlds == 0 else Episodes.stack([episode() for _ in range(worlds)])
    for t in rng.uniform(0.0, 40.0, 4):
        times = t if worlds == 0 else t + rng.uniform(0.0, 3.0, worlds)
        got = task.altitude_reference(times, episodes, 20.0)
        expected = oracle.climb_reference(episodes.positions[..., 2], episodes.takeoff_time, times, task.climb_rate,
                                          20.0)
        assert got.shape == expected.shape
        np.testing.assert_array_equal(got, expected)
