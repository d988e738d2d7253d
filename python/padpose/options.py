"""Option fields that carry their own documentation: an options dataclass declares each setting once, with
its default, one line of help and its bounds, and ``padpose.config.SCHEMA`` reads them from there."""
from __future__ import annotations

from dataclasses import field


def option(default, help: str, min=None, max=None, choices=()):  # noqa: A002 - the config schema's words
    """A dataclass field whose default, help, bounds and (for text) allowed values the flight loop's config
    schema reads (``padpose.config.SCHEMA``): each default is written once, here."""
    return field(default=default, metadata={"help": help, "min": min, "max": max, "choices": tuple(choices)})
