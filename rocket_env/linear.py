"""The plant's frozen-time linear models in python-control: the whole plant for state
feedback (:func:`linearize`), the airframe's transfer functions of Appendix D
(:func:`airframe_models`, :func:`transfer_functions`) and the servo's (:func:`servo_tf`).
python-control is imported on use: ``import rocket_env`` does without it."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from rocket_env.params import RocketParams
from rocket_env.plant import N_STATES, PITCH, ROLL, STATE_NAMES, coefficients, system_matrices
from rocket_env.profile import FlightProfile

if TYPE_CHECKING:
    import control


def _frozen(
    params: RocketParams | None, t: float, profile: FlightProfile | None = None
) -> tuple[RocketParams, np.ndarray, np.ndarray]:
    """(params, A, B) frozen at ``t``, for the rocket off the rail whatever ``t`` is."""
    params = RocketParams() if params is None else params
    profile = FlightProfile.cached(params) if profile is None else profile
    c = coefficients(params, profile, float(t))
    c = dataclasses.replace(c, free=np.ones_like(c.free))
    a, b = system_matrices(params, c)
    return params, a, b


def linearize(t: float, params: RocketParams | None = None) -> control.StateSpace:
    """The whole plant (servos included) frozen at flight time ``t`` (s), for state feedback.

    Returns a continuous-time :class:`control.StateSpace` with the nine states of this module
    (named as in ``STATE_NAMES``), inputs ``e_r, e_p`` (servo drives, rad) and outputs
    ``phi, theta`` (rad). The flap stop is not part of a linear model.

    Examples
    --------
    >>> sys = linearize(3.0)
    >>> sys.nstates, sys.ninputs, sys.noutputs
    (9, 2, 2)
    """
    import control  # imported on use: `import rocket_env` does without it

    _, a, b = _frozen(params, t)
    c_out = np.zeros((2, N_STATES))
    c_out[0, ROLL] = 1.0
    c_out[1, PITCH] = 1.0
    return control.ss(
        a,
        b,
        c_out,
        np.zeros((2, 2)),
        states=list(STATE_NAMES),
        inputs=["e_r", "e_p"],
        outputs=["phi", "theta"],
    )


def airframe_models(
    t: float, params: RocketParams | None = None, profile: FlightProfile | None = None
) -> tuple[control.StateSpace, control.StateSpace]:
    """The airframe blocks of the plant frozen at flight time ``t`` (s), servos excluded.

    Returns ``(roll, pitch)`` state-space models: flap deflection (rad) to roll angle (rad),
    states ``phi, p``; flap deflection (rad) to pitch angle (rad), states ``alpha, theta, q``.
    ``profile`` defaults to the flight of ``params``; pass another (e.g. with its velocity
    scaled, as the design routine's +-10 % check does) to freeze the rocket in other flight
    conditions.
    """
    import control  # imported on use: `import rocket_env` does without it

    _, a, _ = _frozen(params, t, profile)
    roll = control.ss(
        a[2:4, 2:4], a[2:4, 0:1], [[1.0, 0.0]], [[0.0]], inputs=["delta_r"], outputs=["phi"]
    )
    pitch = control.ss(
        a[6:9, 6:9],
        a[6:9, 4:5],
        [[0.0, 1.0, 0.0]],
        [[0.0]],
        inputs=["delta_p"],
        outputs=["theta"],
    )
    return roll, pitch


def transfer_functions(
    t: float, params: RocketParams | None = None
) -> tuple[control.TransferFunction, control.TransferFunction]:
    """Airframe transfer functions at frozen flight time ``t`` (s), servos excluded.

    Returns ``(roll_tf, pitch_tf)``: flap deflection (rad) to roll angle (rad), and flap
    deflection (rad) to pitch angle (rad), as :class:`control.TransferFunction`.

    With the default parameters these are *not* Appendix D's during the burn
    (``t < params.burn_time_s``): jet damping is on (``jet_damping_scale=1``, the project's
    model; the thesis gives no number) and adds to the ``s`` terms of the denominators.
    After burnout jet damping is zero and the two agree. Appendix D's ``roll_NUM/roll_DEN``
    and ``pitch_NUM/pitch_DEN`` at any time are
    ``transfer_functions(t, RocketParams(jet_damping_scale=0.0))``.

    Examples
    --------
    >>> roll, pitch = transfer_functions(3.0)
    >>> roll.den[0][0].size, pitch.den[0][0].size  # second and third order
    (3, 4)

    The roll denominator's ``s`` coefficient (1/s) at 3 s, by default and as Appendix D has
    it (``docs/thesis-notes.md``, item 2), and after burnout, where the two agree:

    >>> from rocket_env.params import RocketParams
    >>> appendix_d = RocketParams(jet_damping_scale=0.0)
    >>> def roll_damping(t, params=None):
    ...     return round(float(transfer_functions(t, params)[0].den[0][0][1]), 4)
    >>> roll_damping(3.0), roll_damping(3.0, appendix_d)
    (0.0337, 0.0281)
    >>> roll_damping(5.0) == roll_damping(5.0, appendix_d)
    True
    """
    import control  # imported on use: `import rocket_env` does without it

    roll, pitch = airframe_models(t, params)
    return (
        trimmed_tf(control.ss2tf(roll), inputs="delta_r", outputs="phi"),
        trimmed_tf(control.ss2tf(pitch), inputs="delta_p", outputs="theta"),
    )


def trimmed_tf(tf: control.TransferFunction, **names: str) -> control.TransferFunction:
    """A SISO transfer function without the round-off leading numerator terms that a
    state-space conversion leaves (``1e-17 s`` beside ``203``): they are not zeros."""
    import control  # imported on use: `import rocket_env` does without it

    num = np.asarray(tf.num[0][0], dtype=float)
    if num.any():
        num = num[int(np.argmax(np.abs(num) > 1e-12 * np.abs(num).max())) :]
    return control.tf(num, np.asarray(tf.den[0][0], dtype=float), **names)


def servo_tf(params: RocketParams | None = None) -> control.TransferFunction:
    """The servo ``1 / (s^2 + c1 s + c0)`` from drive ``e_a`` to deflection (thesis §2)."""
    import control  # imported on use: `import rocket_env` does without it

    params = RocketParams() if params is None else params
    return control.tf(
        [1.0],
        [1.0, params.servo_damping_per_s, params.servo_stiffness_per_s2],
        inputs="e_a",
        outputs="delta",
    )
