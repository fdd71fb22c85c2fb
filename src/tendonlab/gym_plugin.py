"""tendonlab's Gymnasium environment ids, registered without importing the environments.

``gymnasium.make("tendonlab/GoalReach-v0")`` works in any Python that has tendonlab installed,
without ``import tendonlab`` first:

* Gymnasium 0.26-0.29 calls :func:`register_envs` itself, through the ``gymnasium.envs`` entry
  point of tendonlab's package metadata (``[project.entry-points."gymnasium.envs"]``).
* Gymnasium 1.x no longer reads that entry point; the installed ``tendonlab-gymnasium.pth``
  file (read by Python's :mod:`site` at start-up) runs :func:`install_import_hook`, which calls
  :func:`register_envs` right after ``gymnasium.envs`` is first imported, where Gymnasium 0.29
  loaded its plugins. The hook costs nothing until Gymnasium is imported, and imports neither
  Gymnasium nor anything else of tendonlab.
* An editable install (``pip install -e .``) gets the same ``.pth`` file: ``setup.py`` adds it
  to the editable wheel beside setuptools' own path file.

A registration is a table entry: the environment's module (``tendonlab.control.rl.env``) is
imported by ``gymnasium.make``, not here. Each id has its episode length as
``max_episode_steps`` (``gymnasium.make`` adds the ``TimeLimit`` wrapper), equal to the default
task's own truncation. Example::

    import gymnasium as gym

    env = gym.make("tendonlab/GoalReach-v0", robot="sim:structure1")
    obs, info = env.reset(seed=0)
    env.spec.max_episode_steps   # 100
"""

from __future__ import annotations

import sys
from importlib.abc import Loader, MetaPathFinder

__all__ = ["ENVS", "install_import_hook", "register_envs"]

#: Environment id -> (entry point, keyword arguments, max_episode_steps).
ENVS: dict[str, tuple[str, dict, int]] = {
    "tendonlab/ThesisReach-v0": ("tendonlab.control.rl.env:ReachEnv", {"task": "thesis"}, 400),
    "tendonlab/GoalReach-v0": ("tendonlab.control.rl.env:ReachEnv", {"task": "goal"}, 100),
}

#: The module after whose first import the hook registers the ids.
_HOOKED = "gymnasium.envs"


def register_envs() -> None:
    """Register every id of :data:`ENVS` with Gymnasium; ids already registered are left alone.

    Examples
    --------
    >>> import gymnasium
    >>> register_envs()
    >>> gymnasium.spec("tendonlab/GoalReach-v0").max_episode_steps
    100
    """
    from gymnasium.envs.registration import register, registry

    for env_id, (entry_point, kwargs, steps) in ENVS.items():
        if env_id not in registry:
            register(env_id, entry_point=entry_point, kwargs=dict(kwargs), max_episode_steps=steps)


class _RegisterAfter(Loader):
    """Wraps the loader of ``gymnasium.envs``: executes the module, then registers the ids."""

    def __init__(self, loader) -> None:
        self._loader = loader

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        self._loader.exec_module(module)
        try:
            register_envs()
        except Exception as exc:  # a broken registration must never break `import gymnasium`
            print(f"tendonlab: registering the Gymnasium environments failed: {exc}", file=sys.stderr)

    def __getattr__(self, name):  # resources, get_filename, ...: the real loader's
        return getattr(self._loader, name)


class _GymnasiumHook(MetaPathFinder):
    """Finds ``gymnasium.envs`` with the other finders and wraps its loader (once)."""

    def find_spec(self, fullname, path, target=None):
        if fullname != _HOOKED:
            return None
        sys.meta_path.remove(self)  # one import only; also keeps the lookup below from recursing
        for finder in sys.meta_path:
            find = getattr(finder, "find_spec", None)
            spec = find(fullname, path, target) if find is not None else None
            if spec is not None:
                if spec.loader is not None and hasattr(spec.loader, "exec_module"):
                    spec.loader = _RegisterAfter(spec.loader)
                return spec
        return None


def install_import_hook() -> None:
    """Register the ids as soon as Gymnasium is imported (at once if it already is).

    Called by the installed ``tendonlab-gymnasium.pth``; idempotent.

    Examples
    --------
    >>> install_import_hook()
    >>> import gymnasium
    >>> "tendonlab/ThesisReach-v0" in gymnasium.registry
    True
    """
    if _HOOKED in sys.modules:
        register_envs()
        return
    if not any(isinstance(f, _GymnasiumHook) for f in sys.meta_path):
        sys.meta_path.insert(0, _GymnasiumHook())
