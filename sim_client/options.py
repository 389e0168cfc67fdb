"""What the dispatcher and the simulated sensors are set to: one source for every command.

``hailfleet-sim run``, ``demo`` and ``experiment paper`` take the same options
(:func:`add_arguments`), read into one :class:`DispatchOptions`.  From it come the service's
settings (:meth:`DispatchOptions.settings` for the in-process dispatcher,
:meth:`DispatchOptions.environment` for a ``hailfleet serve`` child) and the prior the world's
stationary counter starts from (:meth:`DispatchOptions.prior`), so the two can never disagree.

The long commands share ``--quiet`` too (:func:`add_progress_argument`): their progress bars
go to stderr, and only when it is a terminal (:func:`show_progress`).

This module imports only the standard library when loaded (the engine when a prior is asked
for), so that ``hailfleet-sim --help`` can build every parser at once.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from typing import IO, TYPE_CHECKING, Any

if TYPE_CHECKING:
    from app.engine import Network, Prior

__all__ = ["DispatchOptions", "add_arguments", "add_progress_argument", "show_progress"]


def _positive(value: float | None, name: str) -> None:
    if value is not None:
        from app.engine._validation import positive_float

        positive_float(value, name)


@dataclass(frozen=True, kw_only=True)
class DispatchOptions:
    """The dispatcher's prior and planner settings and the fleet's sensors.

    Attributes
    ----------
    eta : float
        Chance-constrained risk threshold, in (0, 1); also an input of the prior's rule.
    prior_link_alpha : float or None
        Gamma shape of every link's rate prior; None (the service's default): derived by
        :func:`app.engine.exploring_prior` from the network, the horizon and `eta`.
    prior_link_beta : float
        Gamma rate of every link's prior, seconds of observation (60).
    prior_fraction_a, prior_fraction_b : float
        Beta prior of every node's customer fraction (the paper's uniform ``Beta(1, 1)``).
    waiting_link_counts : bool
        The world's what-if sensor (:class:`sim_client.world.World`).

    Raises
    ------
    ValueError
        If a value is out of range; the message names it.

    Examples
    --------
    >>> from app.engine import grid_network
    >>> DispatchOptions(prior_link_alpha=1.0).prior(grid_network(2, 2), 300.0).link_alpha
    1.0
    >>> DispatchOptions().settings(grid_network(2, 2), 300.0)["prior_link_beta"]
    60.0
    """

    eta: float = 0.9
    prior_link_alpha: float | None = None
    prior_link_beta: float = 60.0
    prior_fraction_a: float = 1.0
    prior_fraction_b: float = 1.0
    waiting_link_counts: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.eta, float) and 0.0 < self.eta < 1.0):
            raise ValueError(f"eta must be a float in (0, 1), got {self.eta!r}")
        for name in ("prior_link_alpha", "prior_link_beta", "prior_fraction_a", "prior_fraction_b"):
            _positive(getattr(self, name), name)
        if not isinstance(self.waiting_link_counts, bool):
            raise ValueError("waiting_link_counts must be a bool")

    def prior(self, network: Network, horizon_s: float) -> Prior:
        """The prior the dispatcher plans with on `network`: the configured one, or the one
        :func:`app.engine.exploring_prior` derives (as the service does when
        ``HAILFLEET_PRIOR_LINK_ALPHA`` is unset)."""
        if self.prior_link_alpha is not None:
            from app.engine import Prior

            return Prior(
                self.prior_link_alpha,
                self.prior_link_beta,
                self.prior_fraction_a,
                self.prior_fraction_b,
            )
        from app.dispatching.service import derived_prior  # the service's memo, not a copy

        return derived_prior(
            network,
            horizon_s,
            self.eta,
            self.prior_link_beta,
            self.prior_fraction_a,
            self.prior_fraction_b,
        )

    def settings(self, network: Network, horizon_s: float) -> dict[str, Any]:
        """The prior as :class:`app.settings.Settings` fields, resolved (so the dispatcher and
        the world's stationary counter start from the same numbers); with the
        `waiting_link_counts` sensor, node windows do not inform node rates (a waiting shuttle
        then counts the same pedestrians on the node's links)."""
        p = self.prior(network, horizon_s)
        return {
            "prior_link_alpha": p.link_alpha,
            "prior_link_beta": p.link_beta,
            "prior_fraction_a": p.fraction_a,
            "prior_fraction_b": p.fraction_b,
            "node_window_rates": not self.waiting_link_counts,
        }

    def environment(self) -> dict[str, str]:
        """``HAILFLEET_*`` variables for a ``hailfleet serve`` child: eta and the prior, left
        for the service to derive when `prior_link_alpha` is None."""
        env = {
            "HAILFLEET_ETA": repr(self.eta),
            "HAILFLEET_PRIOR_LINK_BETA": repr(self.prior_link_beta),
            "HAILFLEET_PRIOR_FRACTION_A": repr(self.prior_fraction_a),
            "HAILFLEET_PRIOR_FRACTION_B": repr(self.prior_fraction_b),
        }
        if self.prior_link_alpha is not None:
            env["HAILFLEET_PRIOR_LINK_ALPHA"] = repr(self.prior_link_alpha)
        if self.waiting_link_counts:
            env["HAILFLEET_NODE_WINDOW_RATES"] = "false"
        return env

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> DispatchOptions:
        """The options :func:`add_arguments` added, as parsed."""
        return cls(
            eta=args.eta,
            prior_link_alpha=args.prior_link_alpha,
            prior_link_beta=args.prior_link_beta,
            prior_fraction_a=args.prior_fraction_a,
            prior_fraction_b=args.prior_fraction_b,
            waiting_link_counts=args.waiting_link_counts,
        )


def add_arguments(parser: argparse.ArgumentParser, *, eta: bool = True) -> None:
    """Add the dispatcher's prior and sensor options (and ``--eta`` unless `eta` is False).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        A subcommand's parser.
    eta : bool, default True
        Add ``--eta`` (a command that sweeps eta itself adds its own).
    """
    group = parser.add_argument_group("dispatcher and sensors")
    if eta:
        group.add_argument(
            "--eta", type=float, default=0.9, help="chance-constrained risk threshold (0.9)"
        )
    group.add_argument(
        "--prior-link-alpha",
        type=float,
        default=None,
        help="Gamma shape of every link's rate prior (default: the exploring rule's)",
    )
    group.add_argument(
        "--prior-link-beta",
        type=float,
        default=60.0,
        help="Gamma rate of every link's prior, seconds of observation (60)",
    )
    group.add_argument("--prior-fraction-a", type=float, default=1.0, help="Beta a (1)")
    group.add_argument("--prior-fraction-b", type=float, default=1.0, help="Beta b (1)")
    group.add_argument(
        "--waiting-link-counts",
        action="store_true",
        help="what-if: waiting vehicles also count pedestrians entering each outgoing link",
    )


def add_progress_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--quiet``: no progress bar (there is none anyway when stderr is not a terminal).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        A long-running subcommand's parser.
    """
    parser.add_argument(
        "--quiet",
        action="store_true",
        help="no progress bar on stderr (there is none when stderr is not a terminal)",
    )


def show_progress(quiet: bool, stream: IO[str] | None = None) -> bool:
    """Whether to draw a progress bar: not `quiet`, and `stream` (stderr) is a terminal.

    Parameters
    ----------
    quiet : bool
        ``--quiet`` as parsed.
    stream : file, optional
        Where the bar would go; :data:`sys.stderr` when omitted.

    Returns
    -------
    bool

    Examples
    --------
    >>> import io
    >>> show_progress(False, io.StringIO())
    False
    """
    out = sys.stderr if stream is None else stream
    try:
        return not quiet and out.isatty()
    except ValueError:  # a closed stream
        return False
