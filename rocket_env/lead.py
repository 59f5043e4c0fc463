"""The thesis's lead networks (§5.1, §5.2) and the three ways the env realises them.

Roll ``4(s + 0.2)/(s + 10)``, pitch ``27(s + 0.4)/(s + 20)``. The thesis designs them in
continuous time and never says which form its Simulink model flew, so the env's gain mode
takes ``lead_realization`` (:data:`LEAD_REALIZATIONS`):

* ``"zoh"`` (the default): discretised by zero-order hold at the control period, as
  Appendix D does with ``c2d``, and run as a difference equation once a period;
* ``"tustin"``: discretised by the bilinear (Tustin) transform instead, the same difference
  equation with other coefficients;
* ``"continuous"``: the network itself, its state integrated with the plant within each
  period (``gain (s + z)/(s + p) = gain (1 + (z - p)/(s + p))``: state ``xi' = -p xi + e``,
  output ``gain (e + (z - p) xi)``), so the drive follows the angle between samples.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from rocket_env.fields import check_choice

if TYPE_CHECKING:
    import control


@dataclass(frozen=True)
class Lead:
    """A lead network ``gain (s + zero) / (s + pole)`` (zero, pole > 0, in rad/s)."""

    gain: float
    zero: float
    pole: float

    def tf(self) -> control.TransferFunction:
        """The continuous-time transfer function."""
        import control  # imported on use: `import rocket_env` does without it

        return control.tf([self.gain, self.gain * self.zero], [1.0, self.pole])

    def discrete(self, dt: float, method: str = "zoh") -> tuple[float, float, float]:
        """The coefficients ``(b0, b1, a1)`` of ``(b0 z + b1) / (z + a1)`` at period ``dt``,
        sampled by ``method``: ``"zoh"`` (zero-order hold) or ``"tustin"`` (bilinear)."""
        import control  # imported on use: `import rocket_env` does without it

        check_choice("method", method, DISCRETE_METHODS)
        d = control.sample_system(self.tf(), dt, method=method)
        num = np.atleast_1d(np.squeeze(d.num[0][0]))
        den = np.atleast_1d(np.squeeze(d.den[0][0]))
        num, den = num / den[0], den / den[0]
        return float(num[0]), float(num[1]), float(den[1])


LEAD_REALIZATIONS = ("zoh", "tustin", "continuous")
"""The values of ``lead_realization`` (this module's docstring)."""
DISCRETE_METHODS = ("zoh", "tustin")
"""The realisations that are a difference equation (:meth:`Lead.discrete`'s methods)."""

ROLL_LEAD = Lead(4.0, 0.2, 10.0)
PITCH_LEAD = Lead(27.0, 0.4, 20.0)


class LeadFilter:
    """Both channels' lead networks, realised as ``realization`` says, over arrays.

    ``"zoh"`` and ``"tustin"``: one difference equation,
    ``y_k = b0 e_k + b1 e_{k-1} - a1 y_{k-1}``, channel-wise, on inputs of shape ``(..., 2)``
    (:meth:`step`). ``"continuous"``: the compiled step integrates the networks' states with
    the plant and keeps them in ``y_prev`` (``e_prev`` then holds the error at the last
    control instant); ``gain``, ``zero`` and ``pole`` are the networks' constants, and
    :meth:`step` is refused. ``batch`` is the shape of a batch of independent filters (one
    per env of a vector env): the memory then has shape ``(*batch, 2)``.
    """

    def __init__(
        self,
        dt: float,
        leads: tuple[Lead, Lead] = (ROLL_LEAD, PITCH_LEAD),
        batch: tuple[int, ...] = (),
        realization: str = "zoh",
    ) -> None:
        check_choice("lead_realization", realization, LEAD_REALIZATIONS)
        self.realization = realization
        self.gain = np.array([lead.gain for lead in leads])
        self.zero = np.array([lead.zero for lead in leads])
        self.pole = np.array([lead.pole for lead in leads])
        if realization == "continuous":  # no difference equation: zero coefficients
            coeffs = np.zeros((2, 3))
        else:
            coeffs = np.array([lead.discrete(dt, realization) for lead in leads])  # (b0, b1, a1)
        self.b0, self.b1, self.a1 = coeffs[:, 0], coeffs[:, 1], coeffs[:, 2]
        self.batch = tuple(batch)
        self.e_prev = np.zeros((*self.batch, 2))  # the memory: e_{k-1}, y_{k-1}
        self.y_prev = np.zeros((*self.batch, 2))

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Zero the filter's memory (the error was zero before launch); of the batch's
        ``rows`` only (an index or mask) when given. The memory arrays stay the same objects
        (the compiled env step, ``rocket_env._kernel.Flight``, runs the filter in them)."""
        if rows is None:
            self.e_prev[...] = 0.0
            self.y_prev[...] = 0.0
        else:
            self.e_prev[rows] = 0.0
            self.y_prev[rows] = 0.0

    def step(self, error: np.ndarray) -> np.ndarray:
        """Filter one sample of the (roll, pitch) errors; returns the lead outputs."""
        if self.realization == "continuous":
            raise RuntimeError("a continuous lead network has no difference equation to step")
        y = self.b0 * error + self.b1 * self.e_prev - self.a1 * self.y_prev
        self.e_prev[...] = error
        self.y_prev[...] = y
        return y
