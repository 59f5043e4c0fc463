"""sb3-contrib's ARS as a run of :func:`agents.train.train` trains it.

sb3-contrib's ``ARS`` flies each candidate with SB3's ``evaluate_policy`` and calls the
callbacks' ``on_step`` from there, but without the step's locals and ignoring its answer.
:class:`ARS` gives the callbacks ``evaluate_policy``'s locals (its ``infos`` hold each
finished training flight's window metrics, which ``WindowMetricsCallback`` logs) and stops
at the end of the iteration in which a callback answered False (``train``'s ``after_eval``:
the pruning of ``agents.tune``). The search itself is sb3-contrib's, step for step.
"""

from __future__ import annotations

from typing import Any, TypeVar

from sb3_contrib import ARS as _ContribARS
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import MaybeCallback

__all__ = ["ARS"]

_Self = TypeVar("_Self", bound="ARS")


class ARS(_ContribARS):
    """sb3-contrib's ``ARS`` whose callbacks see each step and can stop the training.

    Takes sb3-contrib's arguments; saved models are sb3-contrib ARS models (``ARS.load``
    of either class reads them).
    """

    _go_on: bool = True

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_go_on"]  # a session's, not the model's

    def _trigger_callback(
        self,
        _locals: dict[str, Any],
        _globals: dict[str, Any],
        callback: BaseCallback,
        n_envs: int,
    ) -> None:
        self.num_timesteps += n_envs
        callback.update_locals(_locals)
        if not callback.on_step():
            self._go_on = False  # finish the iteration: its candidates are half flown

    def learn(  # type: ignore[override]
        self: _Self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "ARS",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> _Self:
        """sb3-contrib's ``ARS.learn`` (single process), that also ends after an iteration
        in which a callback's ``on_step`` returned False."""
        total_steps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        self._go_on = True
        while self.num_timesteps < total_steps and self._go_on:
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            self._do_one_update(callback, None)
            if log_interval is not None and self._n_updates % log_interval == 0:
                self.dump_logs()
        callback.on_training_end()
        return self
