"""Every classical controller by name, with the action mode it flies in.

``rocket-attitude simulate --controller NAME`` and the benchmark build controllers here, so
adding a controller is one entry in :data:`CONTROLLERS`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from baselines.rollout import Policy
from baselines.schedules import SCHEDULES, ScheduledGainPolicy
from rocket_env.fields import check_choice
from rocket_env.lead import LEAD_REALIZATIONS
from rocket_env.params import RocketParams

__all__ = ["CONTROLLERS", "ControllerSpec", "controller_env_kwargs", "make_controller"]


@dataclass(frozen=True)
class ControllerSpec:
    """A named controller: its env action mode, a one-line description, and a factory that
    builds it for a rocket (a controller designed on the model needs the rocket's
    parameters)."""

    name: str
    action_mode: str
    description: str
    factory: Callable[[RocketParams], Policy]


def _schedule(name: str) -> Callable[[RocketParams], Policy]:
    return lambda params: ScheduledGainPolicy(SCHEDULES[name])


def _designed(params: RocketParams) -> Policy:
    from baselines.design import design_schedule

    return ScheduledGainPolicy(design_schedule(params).schedule)


def _pid(params: RocketParams) -> Policy:
    from baselines.pid import PIDPolicy

    return PIDPolicy(params=params)


def _lqr(params: RocketParams) -> Policy:
    from baselines.lqr import LQRPolicy

    return LQRPolicy(params=params)


def _mpc(params: RocketParams) -> Policy:
    from baselines.mpc import MPCPolicy

    return MPCPolicy(params=params)


CONTROLLERS: dict[str, ControllerSpec] = {
    spec.name: spec
    for spec in (
        ControllerSpec(
            "thesis-6.1", "gain", "Table 6.1 gain schedule (thesis §6)", _schedule("thesis-6.1")
        ),
        ControllerSpec(
            "thesis-7.2", "gain", "Table 7.2 gain schedule (thesis §7.1)", _schedule("thesis-7.2")
        ),
        ControllerSpec(
            "thesis-appendix-d",
            "gain",
            "Appendix D's Kr_i / Kp_i gain schedule",
            _schedule("thesis-appendix-d"),
        ),
        ControllerSpec(
            "designed",
            "gain",
            "gain schedule from the design routine (baselines.design)",
            _designed,
        ),
        ControllerSpec(
            "pid", "flap", "PID, gains scheduled on dynamic pressure (baselines.pid)", _pid
        ),
        ControllerSpec(
            "lqr",
            "flap",
            "gain-scheduled LQR with integral action and an observer (baselines.lqr)",
            _lqr,
        ),
        ControllerSpec(
            "mpc",
            "flap",
            "linear time-varying MPC with hard flap limits, OSQP (baselines.mpc)",
            _mpc,
        ),
    )
}


def _check_lead(name: str, lead_realization: str) -> ControllerSpec:
    check_choice("controller", name, sorted(CONTROLLERS))
    check_choice("lead_realization", lead_realization, LEAD_REALIZATIONS)
    spec = CONTROLLERS[name]
    if lead_realization != "zoh" and spec.action_mode != "gain":
        raise ValueError(
            f"lead_realization={lead_realization!r} is for the gain-mode controllers; "
            f"{name!r} flies in action_mode={spec.action_mode!r}, without a lead network"
        )
    return spec


def make_controller(
    name: str, params: RocketParams | None = None, *, lead_realization: str | None = None
) -> Policy:
    """Build the controller ``name`` for the rocket ``params`` (default the thesis rocket).

    With ``lead_realization`` (``rocket_env.lead``: ``"zoh"``, ``"tustin"`` or
    ``"continuous"``) a gain-mode controller (the thesis's loops) is meant for the env whose
    lead network is realised so, and ``baselines.run_episode`` refuses another;
    :func:`controller_env_kwargs` gives that env's keywords. Default None: any env's.

    Raises
    ------
    ValueError
        For an unknown name or realisation, or a realisation other than ``"zoh"`` for a
        flap-mode controller.
    """
    spec = _check_lead(name, "zoh" if lead_realization is None else lead_realization)
    policy = spec.factory(RocketParams() if params is None else params)
    if spec.action_mode == "gain" and lead_realization is not None:
        policy.lead_realization = lead_realization  # type: ignore[attr-defined]
    return policy


def controller_env_kwargs(name: str, lead_realization: str = "zoh") -> dict[str, Any]:
    """The ``gym.make`` keywords of the env controller ``name`` flies in: its action mode,
    and for a gain-mode controller the lead's realisation (checked as
    :func:`make_controller` checks it)."""
    spec = _check_lead(name, lead_realization)
    kwargs: dict[str, Any] = {"action_mode": spec.action_mode}
    if spec.action_mode == "gain":
        kwargs["lead_realization"] = lead_realization
    return kwargs
