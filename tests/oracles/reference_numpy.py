"""The numpy formulas of the built-in references that the compiled kernel replaced (test oracle only;
``graph_kernels.sample_references_into``). Each takes the reference object and a time or an array of times
and returns ``(position, velocity, acceleration)`` with ``(..., d)`` shapes."""

from __future__ import annotations

import numpy as np

from herdsim.envs.benchmark.scenarios import Delayed, StraightLine, StraightThenCircle, ToTarget


def straight_line(ref: StraightLine, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    tt = np.asarray(t, dtype=float)[..., None]
    velocity = np.broadcast_to(ref.velocity, tt.shape[:-1] + ref.velocity.shape).copy()
    return ref.start + tt * ref.velocity, velocity, np.zeros_like(velocity)


def straight_then_circle(ref: StraightThenCircle, t: float | np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    eye = np.eye(ref.start.shape[0])
    ex, ey = eye[0], eye[1]
    tt = np.asarray(t, dtype=float)[..., None]
    on_line = tt < ref.straight_time
    theta = ref.omega * np.maximum(tt - ref.straight_time, 0.0)
    sin, cos = np.sin(theta), np.cos(theta)
    p_line = ref.start + ref.speed * tt * ex
    p_circle = ref.circle_centre + ref.radius * (sin * ex - cos * ey)
    v_line = ref.speed * ex + 0.0 * tt
    v_circle = ref.speed * (cos * ex + sin * ey)
    a_circle = ref.speed * ref.omega * (cos * ey - sin * ex)
    return np.where(on_line, p_line, p_circle), np.where(on_line, v_line, v_circle), np.where(on_line, 0.0, a_circle)


def to_target(ref: ToTarget, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    tt = np.asarray(t, dtype=float)[..., None]
    arrival = ref.arrival_time
    direction = (ref.target - ref.start) / arrival if arrival > 0 else np.zeros_like(ref.start)
    travelled = np.minimum(np.maximum(tt, 0.0), arrival)
    velocity = direction * ((tt >= 0.0) & (tt < arrival))
    return ref.start + direction * travelled, velocity, np.zeros_like(velocity)


def sample(ref: object, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Any built-in reference, a ``Delayed`` one included."""
    if isinstance(ref, Delayed):
        return sample(ref.reference, np.asarray(t, dtype=float) - ref.t0)
    formula = {StraightLine: straight_line, StraightThenCircle: straight_then_circle, ToTarget: to_target}[type(ref)]
    return formula(ref, t)


def climb_reference(start: np.ndarray, takeoff: np.ndarray, t: float | np.ndarray, rate: float,
                    altitude: float) -> np.ndarray:
    """``MissionTask.altitude_reference``: each drone climbs at ``rate`` from its take-off time to ``altitude``."""
    climbed = rate * np.maximum(np.asarray(t, dtype=float)[..., None] - takeoff, 0.0)
    return np.minimum(start + climbed, np.maximum(start, altitude))
