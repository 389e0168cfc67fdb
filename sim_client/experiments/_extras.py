"""What the experiments need beyond the service: matplotlib, for their figures."""

from __future__ import annotations

import importlib.util

__all__ = ["require_figures"]

FIGURES_HINT = "pip install 'hailfleet[experiments]'"


def require_figures(command: str) -> None:
    """Refuse `command` in one line, before it runs, if matplotlib is not installed.

    The service and ``make demo`` draw no figures, so matplotlib is the ``experiments`` extra
    (``make test`` installs it with the development tools).

    Parameters
    ----------
    command : str
        The command, as the message names it (``"experiment paper"``).

    Raises
    ------
    ValueError
        If matplotlib cannot be imported.

    Examples
    --------
    >>> require_figures("experiment paper")  # matplotlib is a development dependency
    """
    if importlib.util.find_spec("matplotlib") is None:
        raise ValueError(f"{command} draws its figures with matplotlib: {FIGURES_HINT}")
