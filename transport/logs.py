"""structlog set-up for transport processes: to stderr (stdout carries results), JSON when not a TTY."""

from __future__ import annotations

import logging
import sys

import structlog


def configure_logging(level: int | str = logging.WARNING, *, force: bool = False) -> None:
    """Configure structlog once (unless `force`), leaving a configuration made by the caller alone.

    `level` is a logging level or its name (`"warning"`, `"info"`, ...). The one logging set-up of
    every process: agents, monitor, launcher, router, self-test."""
    if structlog.is_configured() and not force:
        return
    if isinstance(level, str):
        level = getattr(logging, level.upper(), logging.WARNING)
    renderer: structlog.types.Processor = (
        structlog.dev.ConsoleRenderer() if sys.stderr.isatty() else structlog.processors.JSONRenderer()
    )
    structlog.configure(
        processors=[
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(level),
        logger_factory=structlog.PrintLoggerFactory(sys.stderr),
        cache_logger_on_first_use=True,
    )
