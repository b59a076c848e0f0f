"""Job implementations run by the worker: ``run(ctx) -> metrics``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from app.jobs import distill, evaluate, train

RUNNERS: dict[str, Callable[[Any], dict[str, Any]]] = {
    "evaluate": evaluate.run,
    "distill": distill.run,
    "train": train.run,
}
