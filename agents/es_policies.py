"""The policy families CMA-ES searches (:mod:`agents.es`): linear, scheduled linear (weights
interpolated between knots over flight time or dynamic pressure) and a small torch MLP,
each mapping a population's weight vectors and observations to actions in one call; and
:class:`Flier`, which flies a population's policies over a batch of flights, alone or as
residuals on the LQR's flap commands or on thesis-7.2's gains (``CMAParams.base``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import torch

from agents.hyperparams import ES_BASES, RESIDUAL_OCTAVES, CMAParams
from agents.residual import residual_to_action
from rocket_env.flights import OBS_NAMES

if TYPE_CHECKING:
    from baselines.lqr import LQRPolicy

__all__ = ["Flier", "make_family"]

# Observation indices (rocket_env.flights.OBS_NAMES, then the error integrals).
_CHANNEL_FEATURES = (
    ("roll_error", "roll_rate", "roll_flap", "roll_cmd"),
    ("pitch_error", "pitch_rate", "pitch_flap", "pitch_cmd"),
)
_SHARED_FEATURES = ("time", "qbar")
_INTEGRALS = (10, 11)


class _Family:
    """A policy family: how a weight vector maps a batch of observations to actions."""

    n_params: int

    def initial(self, seed: int) -> np.ndarray:
        """The search's initial mean."""
        raise NotImplementedError

    def act(self, weights: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Actions ``(P, F, 2)`` in [-1, 1] of candidates ``(P, n)`` on observations
        ``(P, F, d)``."""
        raise NotImplementedError


class _AffineFamily(_Family):
    """Linear (one knot) or scheduled linear (weights interpolated between knots)."""

    def __init__(self, hp: CMAParams, obs_dim: int) -> None:
        index = {name: i for i, name in enumerate(OBS_NAMES)}
        if hp.coupling == "full":
            feats = [list(range(obs_dim))] * 2
        elif hp.coupling == "none":  # each action its knots' constants alone
            feats = [[], []]
        else:
            feats = []
            for c, names in enumerate(_CHANNEL_FEATURES):
                f = [index[n] for n in (*names, *_SHARED_FEATURES)]
                if obs_dim > len(OBS_NAMES):  # the error integrals (error_integral=True)
                    f.append(_INTEGRALS[c])
                feats.append(f)
        self.features = [np.array(f, dtype=np.intp) for f in feats]
        self.offsets = np.cumsum([0] + [len(f) + 1 for f in feats])
        self.knots = 1 if hp.policy == "linear" else hp.knots
        self.schedule = index["time" if hp.schedule_on == "time" else "qbar"]
        self.n_params = self.knots * int(self.offsets[-1])

    def initial(self, seed: int) -> np.ndarray:
        return np.zeros(self.n_params)

    def act(self, weights: np.ndarray, obs: np.ndarray) -> np.ndarray:
        p = weights.shape[0]
        per_knot = weights.reshape(p, self.knots, -1)
        if self.knots == 1:
            eff = np.broadcast_to(per_knot, (p, obs.shape[1], per_knot.shape[2]))
        else:  # hat functions over the scaled schedule variable, clipped to [0, 1]
            s = np.clip(obs[..., self.schedule], 0.0, 1.0) * (self.knots - 1)
            lo = np.minimum(np.floor(s).astype(np.int64), self.knots - 2)
            frac = (s - lo)[..., None]
            cand = np.arange(p)[:, None]  # candidate c's knots at each flight's lo
            eff = (1.0 - frac) * per_knot[cand, lo] + frac * per_knot[cand, lo + 1]
        out = np.empty((*obs.shape[:2], 2))
        for c, f in enumerate(self.features):
            w = eff[..., self.offsets[c] : self.offsets[c + 1]]
            out[..., c] = np.einsum("pfj,pfj->pf", w[..., :-1], obs[..., f]) + w[..., -1]
        clipped: np.ndarray = np.clip(out, -1.0, 1.0)
        return clipped


class _MLPFamily(_Family):
    """A torch MLP (tanh hidden layers) of the whole observation, output clipped to [-1, 1];
    a population is evaluated in one call (``torch.func.vmap`` over the candidates)."""

    def __init__(self, hp: CMAParams, obs_dim: int) -> None:
        layers: list[torch.nn.Module] = []
        width = obs_dim
        for h in hp.hidden:
            layers += [torch.nn.Linear(width, h, dtype=torch.float64), torch.nn.Tanh()]
            width = h
        layers.append(torch.nn.Linear(width, 2, dtype=torch.float64))
        self.net = torch.nn.Sequential(*layers)
        self.shapes = {name: p.shape for name, p in self.net.named_parameters()}
        self.n_params = sum(p.numel() for p in self.net.parameters())

    def initial(self, seed: int) -> np.ndarray:
        # torch's default initialisation from the run's seed, the output layer at zero (the
        # first policy commands nothing); torch's global generator is left as it was.
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            for module in self.net.modules():
                if isinstance(module, torch.nn.Linear):
                    module.reset_parameters()
        last = self.net[-1]
        assert isinstance(last, torch.nn.Linear)
        with torch.no_grad():
            last.weight.zero_()
            last.bias.zero_()
        vector = torch.nn.utils.parameters_to_vector(self.net.parameters())
        return vector.detach().numpy().copy()

    def act(self, weights: np.ndarray, obs: np.ndarray) -> np.ndarray:
        flat = torch.from_numpy(np.ascontiguousarray(weights, dtype=np.float64))
        params: dict[str, torch.Tensor] = {}
        start = 0
        for name, shape in self.shapes.items():
            size = math.prod(shape)
            params[name] = flat[:, start : start + size].reshape(-1, *shape)
            start += size

        def one(p: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
            out: torch.Tensor = torch.func.functional_call(self.net, p, (x,))
            return out

        with torch.no_grad():
            z = torch.func.vmap(one)(params, torch.from_numpy(np.asarray(obs, np.float64)))
        clipped: np.ndarray = np.clip(z.numpy(), -1.0, 1.0)
        return clipped


def make_family(hp: CMAParams, obs_dim: int) -> _Family:
    """The policy family of `hp` on observations of `obs_dim` numbers (10, or 12 with the
    error integrals)."""
    return _MLPFamily(hp, obs_dim) if hp.policy == "mlp" else _AffineFamily(hp, obs_dim)


class Flier:
    """A population's policies flown over a batch of flights, one call a control period.

    With ``base="none"`` an action is the family's output; with ``base="lqr"`` it is the
    family's output added to the flap commands of a :class:`baselines.lqr.LQRPolicy`
    (designed on the thesis rocket, one estimator per flight) and clipped to [-1, 1], and
    the LQR is told the summed command (:meth:`~baselines.lqr.TrackingPolicy.applied`), so
    its Kalman filter predicts with what the env applies. The LQR keeps a memory per flight:
    :meth:`reset` before each batch of flights, whose size is then fixed until the next. With
    ``base="thesis-7.2"`` (gain mode) the family's output ``r`` is a residual on Table 7.2's
    gains, flown as the gain action of ``K = clip(K_7.2(t) · 2^r, 0, 20)``
    (:func:`agents.residual.residual_to_action`).

    Parameters
    ----------
    family : the policy family (:func:`make_family`)
    weights : numpy.ndarray
        The candidates' weights ``(P, n_params)``.
    base : {"none", "lqr", "thesis-7.2"}
        ``CMAParams.base``.
    """

    def __init__(self, family: _Family, weights: np.ndarray, base: str = "none") -> None:
        self.family = family
        self.weights = weights
        if base not in ES_BASES:
            raise ValueError(f"base={base!r} is not one of {', '.join(map(repr, ES_BASES))}")
        self._residual_gains = base == "thesis-7.2"
        self._lqr: LQRPolicy | None = None
        if base == "lqr":
            from baselines.lqr import LQRPolicy  # python-control: only when needed

            self._lqr = LQRPolicy()

    def reset(self) -> None:
        """Start new flights: the LQR's memory (estimates, integrals, references) is
        cleared."""
        if self._lqr is not None:
            self._lqr.reset()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(P, F, 2)`` in [-1, 1] on observations ``(P, F, d)``.

        Raises
        ------
        ValueError
            With ``base="lqr"``, if the batch has another number of flights than the calls
            since :meth:`reset` (the LQR keeps one memory per flight).
        """
        action = self.family.act(self.weights, obs)
        if self._residual_gains:  # Table 7.2's gains scaled by 2^r (float32 gain actions)
            flat_obs = obs[..., : len(OBS_NAMES)].reshape(-1, len(OBS_NAMES))
            gains = residual_to_action(action.reshape(-1, 2), flat_obs, RESIDUAL_OCTAVES)
            return gains.astype(np.float64).reshape(action.shape)
        if self._lqr is None:
            return action
        flat = np.asarray(obs[..., : len(OBS_NAMES)], dtype=np.float32).reshape(-1, len(OBS_NAMES))
        try:
            lqr = self._lqr(flat)
        except ValueError as exc:  # another batch size since reset(): say whose reset
            raise ValueError(
                f"the LQR residual's {exc} (ESModel.reset, ModelPolicy.reset)"
            ) from exc
        base = np.asarray(lqr, dtype=np.float64).reshape(action.shape)
        total: np.ndarray = np.clip(base + action, -1.0, 1.0)
        self._lqr.applied(total.reshape(-1, 2))
        return total
