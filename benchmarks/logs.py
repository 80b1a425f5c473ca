"""Logging set-up for the CLI: liftbench logs through ``logging``; backends stay quiet unless verbose."""

from __future__ import annotations

import logging

logging.getLogger("liftbench").addHandler(logging.NullHandler())


def configure_logging(verbose: bool = False) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
