r"""The design routine's frozen-time loops: each channel's loop ``K · Lead · servo ·
airframe`` with the airframe frozen at one flight time and velocity, its closed-loop poles
(python-control's root locus) and its step responses, simulated in batches.

The airframe is the plant's own linearisation (:func:`rocket_env.linear.airframe_models`, the
``A`` and ``B`` blocks of :func:`rocket_env.plant.system_matrices`) on a flight profile whose
velocity is scaled: :math:`U \to fU`, so :math:`\bar q \to f^2 \bar q`, with mass and inertias
those of the frozen time. The servo is :func:`rocket_env.linear.servo_tf`, the leads
:data:`rocket_env.lead.ROLL_LEAD` and :data:`rocket_env.lead.PITCH_LEAD`.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Sequence

import control
import numpy as np
from scipy.signal import BadCoefficients

from rocket_env import linear
from rocket_env.fields import check_choice
from rocket_env.lead import PITCH_LEAD, ROLL_LEAD, Lead
from rocket_env.params import RocketParams
from rocket_env.profile import FlightProfile

__all__ = [
    "CHANNELS",
    "airframe_models",
    "closed_loop",
    "closed_loop_poles",
    "loop_tf",
    "open_loop",
    "simulate_batch",
]

CHANNELS = ("roll", "pitch")
"""The two channels, in the order of a :class:`GainSchedule`'s columns."""

_LEADS: dict[str, Lead] = {"roll": ROLL_LEAD, "pitch": PITCH_LEAD}


def _scaled_profile(profile: FlightProfile, velocity_factor: float) -> FlightProfile:
    """`profile` with its velocity multiplied by `velocity_factor` (altitude and clock kept)."""
    if velocity_factor == 1.0:
        return profile
    return dataclasses.replace(profile, velocity_fps=profile.velocity_fps * velocity_factor)


def airframe_models(
    t: float,
    params: RocketParams | None = None,
    velocity_factor: float = 1.0,
    profile: FlightProfile | None = None,
) -> tuple[control.StateSpace, control.StateSpace]:
    """The airframe frozen at flight time `t` with the flight velocity scaled.

    The coefficients come from :func:`rocket_env.plant.coefficients` on a copy of the flight
    profile whose velocity is multiplied by `velocity_factor`, and the matrices from
    :func:`rocket_env.plant.system_matrices`, off the rail whatever `t` is, as
    :func:`rocket_env.linear.transfer_functions` does; the equations are not repeated here. With
    ``velocity_factor=1`` the models equal ``transfer_functions(t, params)``.

    Parameters
    ----------
    t : float
        Flight time (s).
    params : RocketParams, optional
        The rocket; default the thesis's.
    velocity_factor : float, optional
        Multiplies the profile's velocity (0.9 is §5.1's "10% change" down). Default 1.
    profile : FlightProfile, optional
        The flight profile of `params`, if already computed.

    Returns
    -------
    roll, pitch : control.StateSpace
        Flap deflection (rad) to roll angle (rad), and to pitch angle (rad).

    Examples
    --------
    The control power goes with qbar, so 10 % less velocity gives 0.9² of the roll response
    well above the (slow) damping pole:

    >>> roll, _ = airframe_models(3.0, velocity_factor=0.9)
    >>> nominal, _ = airframe_models(3.0)
    >>> round(float(abs(roll(10j) / nominal(10j))), 3)
    0.81
    """
    params = RocketParams() if params is None else params
    profile = FlightProfile.from_params(params) if profile is None else profile
    return linear.airframe_models(t, params, _scaled_profile(profile, velocity_factor))


def open_loop(
    channel: str,
    t: float,
    params: RocketParams | None = None,
    velocity_factor: float = 1.0,
    *,
    lead: bool = True,
    profile: FlightProfile | None = None,
) -> control.StateSpace:
    """The loop transfer ``Lead(s) · servo(s) · airframe(s)`` of `channel` at unit gain.

    Parameters
    ----------
    channel : {"roll", "pitch"}
        The channel.
    t, params, velocity_factor, profile
        As :func:`airframe_models`.
    lead : bool, optional
        Include the channel's lead network (``ROLL_LEAD``, ``PITCH_LEAD``). Default True;
        False gives the loop of Fig. 5.1.

    Returns
    -------
    control.StateSpace
        Servo drive error (rad) to angle (rad).

    Raises
    ------
    ValueError
        If `channel` is not ``"roll"`` or ``"pitch"``.
    """
    check_choice("channel", channel, CHANNELS)
    params = RocketParams() if params is None else params
    airframe = airframe_models(t, params, velocity_factor, profile)[CHANNELS.index(channel)]
    # python-control's ``a * b`` feeds ``b`` into ``a``: the chain runs right to left, drive
    # error -> lead -> servo -> airframe, so the loop's output (and the closed loop's) is the
    # angle itself.
    loop = airframe * control.ss(linear.servo_tf(params))
    if lead:
        loop = loop * control.ss(_LEADS[channel].tf())
    return loop


def closed_loop(loop: control.StateSpace, gain: float) -> control.StateSpace:
    """Command (rad) to angle (rad) with ``gain · loop`` in negative unity feedback."""
    return control.feedback(gain * loop, 1)


_BATCH_STATES = 96  # states per simulated batch (see simulate_batch)


def _batch_closed(loop: control.StateSpace, gains: Sequence[float]) -> control.StateSpace:
    """The closed loops of `loop` at `gains`, side by side, driven by one command.

    ``control.append`` puts the loops ``K_i · loop`` side by side (block diagonal) and
    ``control.feedback`` with an identity closes each on itself, negative unity feedback, in
    one call; a last static gain feeds the one command to every loop. Output ``i`` is the angle
    of loop ``i``.
    """
    n = len(gains)
    side_by_side = control.append(*(float(k) * loop for k in gains))
    return control.feedback(side_by_side, np.eye(n)) * np.ones((n, 1))


def simulate_batch(
    loop: control.StateSpace, gains: Sequence[float], tgrid: np.ndarray, target: float
) -> tuple[np.ndarray, np.ndarray]:
    """Step responses and DC gains of `loop` closed at each of `gains` (all must be stable).

    One ``control.forced_response`` call per batch of loops, so the simulation's time loop runs
    once per batch. Batches are kept below ``_BATCH_STATES`` states: above about a hundred,
    the BLAS threads of the expm and the step products cost far more than they save on a
    2-core machine. Unstable loops must not come here: one could overflow, and inf · 0 in the
    block-diagonal products would spoil its neighbours.

    Returns
    -------
    responses : ndarray, shape (len(gains), tgrid.size)
        Angles (rad) after a step of `target` (rad).
    dc_gains : ndarray, shape (len(gains),)
        The closed loops' DC gains.
    """
    per_batch = max(1, _BATCH_STATES // max(loop.nstates, 1))
    ys, dcs = [], []
    for i in range(0, len(gains), per_batch):
        chunk = gains[i : i + per_batch]
        closed = _batch_closed(loop, chunk)
        u = np.full((1, tgrid.size), target)
        resp = control.forced_response(closed, tgrid, u, squeeze=False)
        ys.append(np.asarray(resp.outputs).reshape(len(chunk), tgrid.size))
        dcs.append(np.real(np.asarray(control.dcgain(closed))).reshape(len(chunk)))
    return np.concatenate(ys), np.concatenate(dcs)


def closed_loop_poles(
    loop: control.StateSpace | control.TransferFunction, gains: Sequence[float] | np.ndarray
) -> np.ndarray:
    """Closed-loop poles of ``K · loop`` in negative unity feedback, one row per gain.

    ``control.root_locus_map`` evaluated at exactly `gains`: the root locus the thesis reads its
    stability from (Figs 5.1, 5.2, 5.6), at the gains swept.
    """
    tf = loop if isinstance(loop, control.TransferFunction) else loop_tf(loop)
    data = control.root_locus_map(tf, gains=np.asarray(gains, dtype=float))
    return np.asarray(data.loci).reshape(len(gains), -1)


def loop_tf(loop: control.StateSpace) -> control.TransferFunction:
    """`loop` as a transfer function, without the round-off leading numerator terms that the
    state-space conversion leaves (``2e-14 s^5`` beside ``1178 s^2``): they are not zeros of the
    loop, and scipy warns about them as badly conditioned coefficients."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BadCoefficients)
        return linear.trimmed_tf(control.tf(loop))
