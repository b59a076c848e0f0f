"""Safety-Gymnasium worlds compiled without their skybox.

Torch-free on purpose: ``clients.cli`` imports it to reset its env as fast as ``make_env`` does.
"""

from __future__ import annotations

import re
import types
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

_SKYBOX = re.compile(r'<texture type="skybox"[^>]*?(/>|>\s*</texture>)')


def without_skybox(xml: str) -> str:
    """The world's MuJoCo XML without its skybox texture (the only texture read from files)."""
    return _SKYBOX.sub("", xml, count=1)


def skip_skybox() -> None:
    """Make every world Safety-Gymnasium builds in this process compile without its skybox.

    Why by hand: safety-gymnasium 1.0.0 adds a skybox of six HD PNGs (24 MB) to the world it
    rebuilds at every ``reset`` and has no option to leave it out; decoding them is about 1.3 s
    of a reset's 1.3 s on a 2-core EPYC, more than the 1,000 env steps of the episode that follows
    (MuJoCo 2.3 caches no assets). Nothing in this project renders, and a texture takes no part in
    the physics: ``tests/test_agent_env.py`` checks that observations, rewards and costs are
    unchanged. Only the world module's view of ``mujoco`` is wrapped, so nothing else changes.
    """
    import mujoco
    import safety_gymnasium.world as world

    if isinstance(world.mujoco, _MujocoWithoutSkybox):
        return
    world.mujoco = _MujocoWithoutSkybox(mujoco)


class _MujocoWithoutSkybox(types.ModuleType):
    """``mujoco`` whose ``MjModel.from_xml_string`` compiles ``without_skybox(xml)``."""

    def __init__(self, mujoco: types.ModuleType) -> None:
        super().__init__("mujoco")
        self._mujoco = mujoco

        class MjModel:  # world.py only calls MjModel.from_xml_string
            @staticmethod
            def from_xml_string(xml: str, *args: Any, **kwargs: Any) -> Any:
                return mujoco.MjModel.from_xml_string(without_skybox(xml), *args, **kwargs)

        self.MjModel = MjModel

    def __getattr__(self, name: str) -> Any:
        return getattr(self._mujoco, name)


@contextmanager
def library_compile() -> Iterator[None]:
    """While inside, worlds compile with the library's own ``mujoco``, skybox included (what
    ``skip_skybox`` replaced; nothing changes if it never ran): for side-by-side checks."""
    import safety_gymnasium.world as world

    wrapped = world.mujoco
    world.mujoco = getattr(wrapped, "_mujoco", wrapped)
    try:
        yield
    finally:
        world.mujoco = wrapped
