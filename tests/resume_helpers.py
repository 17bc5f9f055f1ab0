"""The exact-resume check that the persistence tests share: a run checkpointed, resumed and compared."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any


def reference_and_resumed(cls: type, make_env: Callable[[], Any], kwargs: dict[str, Any], steps: int, folder: Path,
                          before: int = 2, after: int = 2) -> tuple[Any, Any]:
    """An uninterrupted run of ``before + after`` iterations of ``steps`` env steps, and a run checkpointed after
    ``before`` and resumed from the file for ``after`` more: an exact resume leaves the two alike."""
    reference = cls(env=make_env(), **kwargs)
    reference.learn((before + after) * steps)
    first = cls(env=make_env(), **kwargs)
    first.learn(before * steps)
    first.save_checkpoint(folder / "run.zip")
    resumed = cls.resume(folder / "run.zip", env=make_env())
    resumed.learn(after * steps, reset_num_timesteps=False)
    return reference, resumed
