"""What every ``rocket-attitude`` subcommand is registered with: the handler's type, the
help formatter, and the options several subcommands share (``--out``, seeds, ``--plan``).

The subcommands themselves live by family in :mod:`experiments.cli_classical`,
:mod:`experiments.cli_agents` and :mod:`experiments.cli_benchmark`; :mod:`experiments.cli`
puts them together.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from experiments.argtypes import int_in
from rocket_env.lead import LEAD_REALIZATIONS
from rocket_env.plans import PLANS

__all__ = [
    "PLAN_CHOICES",
    "SEED",
    "AddCommand",
    "Handler",
    "HelpFormatter",
    "lead_option",
    "out_dir",
    "out_option",
]

Handler = Callable[[argparse.Namespace, argparse.ArgumentParser], int]
"""A subcommand: its parsed arguments and its own subparser (for errors) to an exit status."""

AddCommand = Callable[[str, Handler, str, str], argparse.ArgumentParser]
"""Adds a subcommand (name, handler, one-line help, description) and returns its parser."""

PLAN_CHOICES = (*PLANS, "random")
"""``--plan``: the thesis's two plans, or one drawn from the seed (``docs/flight-plans.md``)."""

SEED = int_in(0, 2**32 - 1)
"""The type of every ``--seed``: a seed of ``env.reset`` or of a run."""


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's help ends with its default (argparse's ``(default: ...)``), except
    flags and options without one."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default in (None, False) or action.required:
            return action.help or ""
        return super()._get_help_string(action) or ""


def lead_option(sp: argparse.ArgumentParser, what: str) -> None:
    """Add ``--lead {zoh,tustin,continuous}``: gain mode's lead realisation
    (``rocket_env.lead``), ``what`` saying what it applies to."""
    sp.add_argument(
        "--lead",
        choices=LEAD_REALIZATIONS,
        default="zoh",
        help=f"how {what} realises the lead network: zoh (sampled by zero-order hold, the "
        "default), tustin (bilinear transform) or continuous (integrated with the plant); "
        "rocket_env.lead",
    )


def out_option(sp: argparse.ArgumentParser, what: str = "output directory") -> None:
    """Add the required ``--out DIR`` option to the subparser `sp`."""
    sp.add_argument("--out", required=True, metavar="DIR", help=f"{what} (created)")


def out_dir(args: argparse.Namespace, parser: argparse.ArgumentParser) -> Path:
    """``--out`` as a path, reported as a usage error if it exists and is not a directory."""
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out} exists and is not a directory")
    return out
